"""The guard: an audit hook (PEP 578) that narrows what code in a worker may do.

Armed before any submission code runs, it refuses reading the grader's files (the repository,
the kit under test, the grading folder, other workers' folders), writing outside the worker's
own folder, creating links (symbolic or hard), and starting processes or interpreters, signals,
sockets, ctypes and walking the interpreter's objects. An audit hook sees only what Python code does: native code (TensorFlow's
own file operations) gets past it, so where the grader runs as root the unprivileged user and
file permissions are the real wall; the hook also holds where users cannot be switched.
"""
from __future__ import annotations

import os
import sys

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
_BLOCKED = {
    "os.fork": "start processes", "os.forkpty": "start processes", "os.exec": "start programs",
    "os.posix_spawn": "start programs", "os.spawn": "start programs", "os.system": "run shell commands",
    "subprocess.Popen": "start programs", "pty.spawn": "start programs",
    "os.kill": "send signals", "os.killpg": "send signals", "signal.pthread_kill": "send signals",
    "socket.connect": "open network connections", "socket.bind": "open network connections",
    "socket.sendto": "open network connections", "socket.sendmsg": "open network connections",
    "socket.getaddrinfo": "open network connections", "socket.gethostbyname": "open network connections",
    "ctypes.dlopen": "load C libraries", "ctypes.dlsym": "load C libraries",
    "ctypes.dlsym/handle": "load C libraries", "ctypes.call_function": "call C functions",
    "ctypes.cdata": "read raw memory", "ctypes.addressof": "read raw memory",
    "ctypes.string_at": "read raw memory", "ctypes.PyObj_FromPtr": "read raw memory",
    "gc.get_objects": "walk the interpreter's objects", "gc.get_referrers": "walk the interpreter's objects",
    "gc.get_referents": "walk the interpreter's objects", "sys.setprofile": "trace the worker",
    "sys.settrace": "trace the worker", "sys._current_frames": "read other threads' frames",
    "os.setuid": "change user", "os.setgid": "change user", "os.setresuid": "change user",
    "resource.setrlimit": "change the resource limits", "resource.prlimit": "change the resource limits",
    "os.chroot": "change the root folder", "sqlite3.connect": "open databases",
    "webbrowser.open": "open a browser", "ftplib.connect": "open network connections",
    # A subinterpreter has no audit hook of this one's: creating one is refused (3.8+: every
    # way in, _xxsubinterpreters / _interpreters / _testcapi.run_in_subinterp, raises this).
    "cpython.PyInterpreterState_New": "start interpreters",
    "urllib.Request": "open network connections", "http.client.connect": "open network connections",
    # A planted link turns a write of the grader's (root's) into a write elsewhere. pathlib's
    # symlink_to / hardlink_to, shutil's copies of links and tarfile raise these events too.
    "os.symlink": "create links", "os.link": "create links",
}
_PATH_WRITES = {"os.remove", "os.rename", "os.rmdir", "os.mkdir", "os.chmod", "os.chown",
                "os.truncate", "os.utime", "os.chflags", "os.lchflags",
                "os.mkfifo", "os.mknod", "shutil.rmtree", "shutil.move", "os.setxattr",
                "os.removexattr"}
_PATH_READS = {"os.listdir", "os.scandir", "os.chdir", "glob.glob", "os.walk", "os.fwalk",
               "os.getxattr", "os.listxattr"}
_PATH_COPIES = {"shutil.copyfile", "shutil.copytree", "shutil.copymode", "shutil.copystat"}  # (src, dst)


def _under(path: str, roots) -> str | None:
    for root in roots:
        if path == root or path.startswith(root.rstrip("/") + "/"):
            return root
    return None


def _make_guard(deny_read, allow_read, allow_write, what="the code under test"):
    """An audit hook enforcing the policy; everything it needs lives in its closure."""
    deny_read = tuple(os.path.realpath(p) for p in deny_read)
    allow_read = tuple(os.path.realpath(p) for p in allow_read)
    allow_write = tuple(os.path.realpath(p) for p in allow_write) + ("/dev/null",)
    blocked = dict(_BLOCKED)
    path_writes, path_reads, copies = frozenset(_PATH_WRITES), frozenset(_PATH_READS), frozenset(_PATH_COPIES)
    realpath, fspath = os.path.realpath, os.fspath

    def readable(p):
        deny = _under(p, deny_read)
        if deny is None:
            return True
        allow = _under(p, allow_read + allow_write)  # the more specific rule wins
        return allow is not None and len(allow) >= len(deny)

    def norm(p):
        if isinstance(p, int) or p is None:
            return None
        try:
            p = fspath(p)
            if isinstance(p, bytes):
                p = p.decode("utf-8", "surrogateescape")
            return realpath(p)
        except (TypeError, ValueError):
            return None

    cut = frozenset(_CUT_MODULES)
    interp = frozenset(_INTERPRETER_MODULES)

    def guard(event, args):
        if event in blocked:
            raise PermissionError(f"{what} may not {blocked[event]} ({event})")
        if event == "import" and args and args[0] in cut:
            raise PermissionError(f"{what} may not start processes (import {args[0]})")
        if event == "import" and args and isinstance(args[0], str) and (
                args[0] in interp or args[0].partition(".")[0] in interp):
            raise PermissionError(f"{what} may not start interpreters (import {args[0]})")
        if event == "open":
            path = norm(args[0])
            if path is None:
                return
            mode, flags = args[1], args[2] if len(args) > 2 else 0
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
                (isinstance(flags, int) and flags & _WRITE_FLAGS)
            if writing and _under(path, allow_write) is None:
                raise PermissionError(f"{what} may write only in its own folder, not {args[0]!r}")
            if not readable(path):
                raise PermissionError(f"{what} may not read {args[0]!r}: a check's code reads only its "
                                      "inputs, its own folder and the installed packages, not the kit's files")
        elif event in path_writes or event in path_reads or event in copies:
            for i, a in enumerate(args[:2]):
                path = norm(a) if isinstance(a, (str, bytes, os.PathLike)) else None
                if path is None:
                    continue
                write = event in path_writes or (event in copies and i == 1)
                if write and _under(path, allow_write) is None:
                    raise PermissionError(f"{what} may change files only in its own folder ({event} {a!r})")
                if not readable(path):
                    raise PermissionError(f"{what} may not read {a!r} ({event}): a check's code reads only "
                                          "its inputs, its own folder and the installed packages")

    return guard


# C modules that start processes below the audit events (subprocess.Popen raises its event in
# Python, then calls _posixsubprocess.fork_exec): taken out of reach before the guard is armed.
_CUT_MODULES = ("_posixsubprocess",)
# Modules that create subinterpreters (3.10-3.14 and the PyPI backport), and CPython's test
# modules that can: not importable behind the guard. _testcapi.run_in_subinterp swaps out the
# thread state first, so the creation event above never reaches this interpreter's hook.
_INTERPRETER_MODULES = ("_xxsubinterpreters", "_interpreters", "_xxinterpchannels", "_interpchannels",
                        "_interpqueues", "_xxinterpqueues", "concurrent.interpreters", "interpreters",
                        "interpreters_backport", "_testcapi", "_testinternalcapi")


def arm(deny_read, allow_read, allow_write, what="the code under test") -> None:
    """Install the guard for the rest of this process (an audit hook cannot be removed)."""
    for name in _INTERPRETER_MODULES:  # imported before the guard: out of reach (no import event)
        if sys.modules.pop(name, None) is not None:
            for mod in list(sys.modules.values()):
                if getattr(mod, name.rpartition(".")[2], None) is not None and mod.__name__ != "sys":
                    try:
                        setattr(mod, name.rpartition(".")[2], None)
                    except (AttributeError, TypeError):
                        pass
    for name in _CUT_MODULES:
        sys.modules.pop(name, None)
        for mod in list(sys.modules.values()):
            if getattr(mod, name, None) is not None:
                try:
                    setattr(mod, name, None)
                except (AttributeError, TypeError):
                    pass
    sys.addaudithook(_make_guard(deny_read, allow_read, allow_write, what))
