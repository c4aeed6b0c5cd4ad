"""How a worker process starts: the zygote that imports the heavy libraries once and forks a
worker per part, a worker of its own (spawn), and a script run behind the guard; then runtime
serves the requests."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from grader.sandbox.worker import guard, walls

from grader.sandbox.worker import runtime


PRELOAD = {0: ("ctypes", "numpy", "tensorflow", "keras"),
           -1: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "sklearn.svm", "skimage.feature",
                "PIL.Image", "gymnasium"),  # the zygote: every problem's
           1: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "sklearn.svm", "skimage.feature"),
           2: ("numpy", "tensorflow", "keras", "matplotlib.pyplot", "PIL.Image"),
           3: ("numpy", "tensorflow", "keras", "gymnasium", "matplotlib.pyplot")}


def _preload(problem: int) -> None:
    """Import the heavy libraries before any submission code (TensorFlow's start-up noise hidden)."""
    import importlib
    import warnings
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    try:
        for name in ("ctypes",) + PRELOAD.get(problem, PRELOAD[0]):
            try:
                importlib.import_module(name)
            except Exception:
                pass
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def zygote_main(ctl_fd: int) -> None:
    """--zygote FD: import the libraries once, then fork one worker per
    request (a fork after importing TensorFlow, before any op runs, is safe and saves its
    3-10 s start-up per part). Requests come on a Unix socket with the worker's two pipe ends
    attached; the answer is the worker's pid. The zygote runs no submission code."""
    os.umask(0o077)
    _import_for_forks()
    _zygote_loop(ctl_fd)


def _import_for_forks() -> None:
    """Every problem's libraries and libc imported before any fork, their objects left out of
    every later garbage collection (gc.freeze): a collection in a forked child would otherwise
    walk them all, and write to their pages."""
    import gc
    _preload(-1)
    walls.prepare()
    gc.collect()
    gc.freeze()


def trusted_main(setup_fd: int) -> None:
    """--trusted SETUP_FD: the libraries imported once for the grading's test process and its
    zygote. This process forks the zygote first, then becomes the trusted test process:
    its environment, folder and command (`-m MODULE ARGS`) come on SETUP_FD, read only after the fork,
    so that nothing of the trusted side was ever in the zygote, nor in a worker it forks."""
    import socket
    import warnings
    filters = warnings.filters[:]
    _import_for_forks()
    ctl, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    log_r, log_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the zygote: a session of its own; its output (and its workers') to the log
        try:
            ctl.close()
            for fd in (setup_fd, log_r):
                os.close(fd)
            os.setsid()
            null = os.open(os.devnull, os.O_RDONLY)
            os.dup2(null, 0)
            os.dup2(log_w, 1)
            os.dup2(log_w, 2)
            for fd in (null, log_w):
                os.close(fd)
            os.umask(0o077)
            _zygote_loop(theirs.detach())
            os._exit(0)
        except BaseException:  # noqa: BLE001 (it must never go on as the trusted process)
            import traceback
            traceback.print_exc()
            os._exit(70)
    theirs.close()
    os.close(log_w)
    with os.fdopen(setup_fd, "rb") as f:
        setup = json.loads(f.read())
    warnings.filters[:] = filters
    own = Path(__file__).resolve().parents[3]  # the runtime copy this process started from
    for name, module in list(sys.modules.items()):  # the trusted side imports the grader's own
        if Path(getattr(module, "__file__", None) or "/").resolve().is_relative_to(own):
            del sys.modules[name]
    # As `python -m` has it: the folder it starts in, then $PYTHONPATH, then the rest.
    extra = [p for p in setup["env"].get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [setup["cwd"], *extra] + [p for p in sys.path if p and not Path(p).resolve().is_relative_to(own)]
    os.environ.clear()
    os.environ.update(setup["env"], KIT_ZYGOTE=f"{pid}:{ctl.detach()}:{log_r}")
    import tempfile
    tempfile.tempdir = None
    os.chdir(setup["cwd"])
    import runpy
    sys.argv = [setup["module"], *setup["args"]]  # as `python -m MODULE ARGS`
    runpy.run_module(setup["module"], run_name="__main__", alter_sys=True)


def _zygote_loop(ctl_fd: int) -> None:
    """Serve the zygote's requests on the socket ctl_fd until its other end closes."""
    import socket
    ctl = socket.socket(fileno=ctl_fd)
    ctl.sendall(b"ready\n")
    statuses: dict[int, int] = {}
    while True:
        try:
            msg, fds, _, _ = socket.recv_fds(ctl, 65536, 2)
        except OSError:
            return
        if not msg:
            return
        request = json.loads(msg)
        while True:  # reap the workers that ended, keeping their exit status for the trusted side
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            statuses[pid] = status
        if request["op"] == "status":
            pid, status, waited = request["pid"], None, 0.0
            while pid not in statuses and waited < 5:
                try:
                    got, st = os.waitpid(pid, os.WNOHANG)
                except ChildProcessError:
                    break
                if got:
                    statuses[got] = st
                    break
                import time
                time.sleep(0.05)
                waited += 0.05
            status = statuses.pop(pid, None)
            code = None if status is None else (os.waitstatus_to_exitcode(status))
            ctl.sendall(json.dumps({"code": code}).encode() + b"\n")
            continue
        pid = os.fork()
        if pid == 0:
            try:
                ctl.close()
                _become(request)
            except BaseException:
                os._exit(70)  # never run submission code as anyone else
            if request["op"] == "script":
                _script_child(request["rules"], fds)
            runtime.serve(fds[0], fds[1])
            os._exit(0)
        for fd in fds:
            os.close(fd)
        ctl.sendall(json.dumps({"pid": pid}).encode() + b"\n")


def _become(request: dict) -> None:
    """In a forked child of the zygote: a session of its own, private temporary folders, the
    request's environment, folder and limits, then the student user (raises when it cannot)."""
    os.setsid()  # a session of its own: killpg stops it and all it may start
    if request.get("keep") is not None:
        walls.private_temp(request["keep"])  # as root: empty temp folders of its own
    os.environ.update(request["env"])
    import tempfile
    tempfile.tempdir = None  # the zygote's was cached at import: take this TMPDIR
    os.chdir(request["home"])
    import resource
    cpu = int(request.get("cpu_s", 0))
    if cpu:
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))
    if request.get("uid") is not None:  # the zygote is root's: the child switches
        resource.setrlimit(resource.RLIMIT_NPROC, (int(request["nproc"]),) * 2)
        os.setgroups([])
        os.setgid(int(request["gid"]))
        os.setuid(int(request["uid"]))
        if os.getuid() != int(request["uid"]) or os.geteuid() == 0:
            raise PermissionError("the switch to the student user failed")


def _script_child(rules: str, fds) -> None:
    """A script run forked from the zygote (its libraries already imported): stdout and stderr
    are the two pipes the trusted side passed; it ends as `python SCRIPT` would."""
    import atexit
    import traceback
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(fds[0], 1)
    os.dup2(fds[1], 2)
    for fd in (null, *fds):
        os.close(fd)
    code = 0
    try:
        run_script_main([rules])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1
        if not isinstance(exc.code, int) and exc.code is not None:
            print(exc.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 (as the interpreter does: the traceback, status 1)
        traceback.print_exc()
        code = 1
    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code & 0xFF)


def main(argv: list[str]) -> None:
    """RFD WFD PROBLEM: one worker in a fresh interpreter (the "spawn" mode)."""
    rfd, wfd, problem = int(argv[0]), int(argv[1]), int(argv[2])
    os.umask(0o077)
    _preload(problem)
    runtime.serve(rfd, wfd)


def run_script_main(argv: list[str]) -> None:
    """--script POLICY.json SCRIPT ARGS...: run a student's script as
    `python SCRIPT ARGS` would, with the guard armed (end-to-end checks)."""
    import runpy
    policy = json.loads(Path(argv[0]).read_text())
    given = policy.get("argv") or argv[1:]   # in the rules file: off the command line
    script, args = given[0], given[1:]
    problem_dir = str(Path(script).resolve().parent)
    sys.path.insert(0, problem_dir)  # as `python SCRIPT` puts the script's folder first
    sys.argv = [script, *args]
    _preload(int(policy.get("problem", 0)))  # TensorFlow loads its C libraries before the guard
    guard.arm(policy["deny_read"], policy["allow_read"] + [problem_dir], policy["allow_write"],
        what="the script under test")
    runpy.run_path(script, run_name="__main__")


def cli(argv: list[str]) -> None:
    """The worker's command line (client.py starts it):

        --zygote FD                 import the libraries once, fork a worker per request
        --trusted SETUP_FD          import them once for a zygote and the grading's test process
        --script POLICY             run a student's script (named in POLICY) with the guard armed
        RFD WFD PROBLEM             one worker in a fresh interpreter (no zygote)
    """
    if argv and argv[0] == "--script":
        run_script_main(argv[1:])
    elif argv and argv[0] == "--zygote":
        zygote_main(int(argv[1]))
    elif argv and argv[0] == "--trusted":
        trusted_main(int(argv[1]))
    else:
        main(argv)
