"""Worker processes for the submission's code: the trusted side (issue 8).

    w = kit.worker("1.ii")                        # this run's worker of part 1.ii
    value = w.call(probes_p1.call_output, W, b, x)  # runs in the worker; values come back
    w.printed, w.dir, w.new_dir("train")

The trusted pytest process (tests, reference, results) never runs submission code. Each handout
part gets a worker process of its own (per kit root), started on first use from a fresh folder:

    <sandbox root>/runtime/sandbox.py          the worker runtime (read-only for the worker)
    <sandbox root>/w<N>/code/                   what the worker may import (read-only for it):
        Problem_<n>/part/<graded>.py            the submission's regions of the part, the
                                                reference's other regions (kit.splice)
        Problem_<n>/whole/<graded>.py           the submission's files as handed in
        Problem_<n>/given/<given>.py            the kit's given files
        support/problem_<n>/*.py                probe modules and test helpers (no tests)
    <sandbox root>/w<N>/home/                   its cwd, HOME and TMPDIR: the only place it writes

Where this process runs as root and the user $KIT_SANDBOX_USER (default grader-student) exists,
the worker runs as that user: the repository's reference, tests and tools are made unreadable to
other users, and everything the user leaves behind (processes, files in /tmp) is removed when a
worker ends. Everywhere, the worker has limits on memory, CPU time and file size, a wall-time
budget per part (tests/points.toml [time_limits]), and an audit-hook guard (tests/sandbox.py).
"""
from __future__ import annotations

import atexit
import builtins
import os
import pickle
import secrets
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import kit
import sandbox

DEFAULT_BUDGET = 45.0     # seconds of worker time per part, unless [time_limits] says otherwise
START_TIMEOUT = 120.0     # a worker that is not ready after this long is not coming
MEMORY_GB = float(os.environ.get("KIT_SANDBOX_MEMORY_GB", "8"))  # address space (TensorFlow ~3)
FILE_SIZE_MB = 512
PROCESSES = 512           # threads count too (TensorFlow starts dozens); only for the own user
LOG_LIMIT = 256 * 1024    # the worker's raw stdout/stderr kept for the grader

# How workers start: "fork" (Linux: forked from a zygote that imported TensorFlow once),
# "spawn" (a fresh interpreter per worker: macOS, where forking after TensorFlow is unsafe), or
# "inprocess" (Windows, which has neither fork nor fd passing: no isolation, for a student's own
# self-checks only; grade.py refuses to grade that way).
MODE = os.environ.get("KIT_SANDBOX") or (
    "inprocess" if os.name == "nt" else "fork" if sys.platform.startswith("linux") else "spawn")
_ROOT: Path | None = None
_ATEXIT: list = []
_WORKERS: dict[tuple, "Worker"] = {}
_SERIAL = [0]


# ---- errors the tests see ---------------------------------------------------------------------

class SubmissionRaised(Exception):
    """An error raised by the submission's code inside the worker (its class is also the builtin
    type that was raised, where that is a builtin: `except NotImplementedError` works)."""

    def __init__(self, record: dict):
        self.type_name = record.get("type", "Exception")
        self.message = record.get("message", "")
        self.frames = list(record.get("frames") or [])
        self.hint = record.get("hint")
        self.import_error = bool(record.get("import_error"))
        super().__init__(self.message)

    def __str__(self):
        return self.message if self.import_error else f"{self.type_name}: {self.message}"


class WorkerFailed(Exception):
    """The worker was stopped (time budget) or ended (exit, crash, a limit) during a call."""


_SAFE_BUILTINS = ("ArithmeticError", "AssertionError", "AttributeError", "BufferError", "EOFError",
                  "FileNotFoundError", "FloatingPointError", "ImportError", "IndexError", "KeyError",
                  "LookupError", "MemoryError", "ModuleNotFoundError", "NameError",
                  "NotImplementedError", "OSError", "OverflowError", "PermissionError",
                  "RecursionError", "RuntimeError", "StopIteration", "TypeError", "UnboundLocalError",
                  "ValueError", "ZeroDivisionError")
_ERROR_CLASSES: dict[str, type] = {}


def _raised(record: dict) -> SubmissionRaised:
    name = record.get("type", "")
    base = getattr(builtins, name, None) if name in _SAFE_BUILTINS and record.get("module") == "builtins" else None
    if base is None:
        return SubmissionRaised(record)
    if name not in _ERROR_CLASSES:
        _ERROR_CLASSES[name] = type(f"Submission{name}", (SubmissionRaised, base), {})
    return _ERROR_CLASSES[name](record)


# ---- the sandbox: root folder, user, policy ---------------------------------------------------

def sandbox_user():
    """The pwd entry of the unprivileged user, when this process is root and the user exists."""
    if os.geteuid() != 0:
        return None
    import pwd
    try:
        return pwd.getpwnam(os.environ.get("KIT_SANDBOX_USER", "grader-student"))
    except KeyError:
        return None


def isolation_mode() -> str:
    user = sandbox_user()
    if user is not None:
        return f"worker processes as user {user.pw_name} (unprivileged), with the guard"
    if os.geteuid() == 0:
        return "worker processes as root with the guard (no user grader-student: create it)"
    return "worker processes as this user, with the guard"


def _root() -> Path:
    global _ROOT
    if _ROOT is None:
        base = os.environ.get("KIT_SANDBOX_ROOT")
        _ROOT = Path(tempfile.mkdtemp(prefix="kit-sandbox-", dir=base))
        os.chmod(_ROOT, 0o711)   # the worker user may pass through, not list
        runtime = _ROOT / "runtime"
        runtime.mkdir()
        shutil.copy2(Path(sandbox.__file__), runtime / "sandbox.py")
        os.chmod(runtime, 0o755)
        os.chmod(runtime / "sandbox.py", 0o644)
        if sandbox_user() is not None:
            _harden_repository()
        if not _ATEXIT:
            atexit.register(stop_all, True)
            _ATEXIT.append(True)
    return _ROOT


def _harden_repository() -> None:
    """As root, with a worker user: the reference, the tests and the tools become unreadable to
    other users (the repository itself stays passable, for a virtual environment inside it)."""
    keep = {Path(sys.prefix).resolve()}
    repo = kit.REPO_ROOT
    for entry in repo.iterdir():
        if any(entry.resolve() == k or k.is_relative_to(entry.resolve()) for k in keep):
            continue
        try:
            mode = entry.lstat().st_mode
            if not entry.is_symlink():
                os.chmod(entry, mode & ~0o007)
        except OSError:
            pass
    try:
        os.chmod(repo, (repo.stat().st_mode & ~0o007) | 0o001)
    except OSError:
        pass


def _deny_read() -> list[str]:
    deny = [str(kit.REPO_ROOT), str(kit.KIT_ROOT)]
    deny += [p for p in os.environ.get("KIT_SANDBOX_DENY", "").split(os.pathsep) if p]
    basetemp = os.environ.get("KIT_BASETEMP")
    if basetemp:
        deny.append(basetemp)
    return deny


def _allow_read() -> list[str]:
    allow = [sys.prefix, sys.base_prefix, sys.exec_prefix, str(kit.datasets_dir())]
    allow += [str(kit.REPO_ROOT / place) for place in kit.KIT_DATA_PLACES.values()
              if place != "Problem_1"]
    allow.append(str(kit.REPO_ROOT / "Problem_1" / "pedestrian_dataset.npz"))
    return [p for p in allow if p]


def _limits(cpu_s: float, user):
    import resource

    def apply():
        def setlimit(which, value):
            try:
                resource.setrlimit(which, (value, value))
            except (ValueError, OSError):
                pass
        if cpu_s:
            setlimit(resource.RLIMIT_CPU, int(cpu_s))
        setlimit(resource.RLIMIT_AS, int(MEMORY_GB * 2**30))
        setlimit(resource.RLIMIT_FSIZE, FILE_SIZE_MB * 2**20)
        setlimit(resource.RLIMIT_CORE, 0)
        if user is not None:
            setlimit(resource.RLIMIT_NPROC, PROCESSES)
            os.setgroups([])
            os.setgid(user.pw_gid)
            os.setuid(user.pw_uid)
    return apply


def _env(home: Path) -> dict:
    """A small, explicit environment: nothing of the grader's leaks in."""
    return {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(home), "TMPDIR": str(home),
            "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy",
            "CUDA_VISIBLE_DEVICES": "", "TF_CPP_MIN_LOG_LEVEL": "2", "KERAS_HOME": str(home / ".keras"),
            "MPLCONFIGDIR": str(home / ".matplotlib"), "KIT_DATASETS": str(kit.datasets_dir()),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", str(os.cpu_count() or 1)),
            "KIT_SANDBOX_TAG": TAG}


def _own(path: Path, user) -> None:
    """Give one fresh folder to the worker user (never through a link it may have planted)."""
    if user is not None:
        os.chown(path, user.pw_uid, user.pw_gid, follow_symlinks=False)


def own_tree(root: Path, user) -> None:
    """Give a folder and everything in it to the worker user, as root, safely: walked with
    directory descriptors and lchown, so a link the student's code planted there (to the
    reference, say) is never followed, even if it swaps a folder for a link meanwhile."""
    if user is None:
        return
    uid, gid = user.pw_uid, user.pw_gid
    os.chown(root, uid, gid, follow_symlinks=False)
    for _, dirnames, filenames, dirfd in os.fwalk(root, follow_symlinks=False):
        for name in dirnames + filenames:
            try:
                os.chown(name, uid, gid, dir_fd=dirfd, follow_symlinks=False)
            except OSError:
                pass


# Every process this run starts for submission code carries this tag in its environment, so that
# what a worker left behind can be found and killed without touching other runs' workers.
TAG = os.environ.get("KIT_SANDBOX_TAG") or secrets.token_hex(8)


def _kill_user(uid: int, tag: str | None = TAG) -> None:
    """Kill the processes of `uid` that carry `tag` (every one of them with tag=None)."""
    needle = f"KIT_SANDBOX_TAG={tag}".encode() if tag else None
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if entry.stat().st_uid != uid or int(entry.name) == os.getpid():
                    continue
                if needle is not None and needle not in (entry / "environ").read_bytes():
                    continue
                os.kill(int(entry.name), signal.SIGKILL)
            except (OSError, ProcessLookupError):
                pass


def _remove_user_files(uid: int) -> None:
    """What the worker user left in the shared temporary folders (a stash for a later part)."""
    for top in ("/tmp", "/var/tmp", "/dev/shm"):
        try:
            entries = list(os.scandir(top))
        except OSError:
            continue
        for entry in entries:
            try:
                if entry.stat(follow_symlinks=False).st_uid != uid:
                    continue
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    os.unlink(entry.path)
            except OSError:
                pass


# ---- one worker process -----------------------------------------------------------------------

class _Zygote:
    """`python sandbox.py --zygote`: the libraries imported once, a worker forked per part."""

    def __init__(self):
        import socket
        self.user = sandbox_user()
        self.folder = _root() / f"zygote-{secrets.token_hex(8)}"
        self.folder.mkdir()
        os.chmod(self.folder, 0o700)
        _own(self.folder, self.user)
        self.ctl, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-I", "-u", "-B", str(_root() / "runtime" / "sandbox.py"), "--zygote",
                 str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), cwd=self.folder, env=_env(self.folder),
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=_limits(0, self.user))
        finally:
            theirs.close()
        self.log = bytearray()
        threading.Thread(target=self._drain, daemon=True).start()
        self._buffer = b""
        self.ctl.settimeout(START_TIMEOUT)
        try:
            if self._line() != b"ready":
                raise EOFError("it sent something else than 'ready'")
        except (EOFError, OSError) as exc:
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()
            time.sleep(0.2)  # the rest of its output
            log = bytes(self.log[-1500:]).decode("utf-8", "replace").strip()
            who = f"the user {self.user.pw_name}" if self.user else "this user"
            raise EOFError(f"the worker zygote did not start ({exc}); can {who} run {sys.executable} "
                           "and import its packages? (the folders above them must be passable: "
                           "chmod o+x; or set KIT_SANDBOX_USER to another user). Its output:\n"
                           + log) from None

    def _drain(self):
        for chunk in iter(lambda: self.proc.stdout.read(65536), b""):
            if len(self.log) < LOG_LIMIT:
                self.log += chunk[:LOG_LIMIT - len(self.log)]

    def _line(self) -> bytes:
        while b"\n" not in self._buffer:
            chunk = self.ctl.recv(65536)
            if not chunk:
                raise EOFError("the worker zygote ended")
            self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line

    def alive(self) -> bool:
        return self.proc.poll() is None

    def fork(self, home: Path, fds, cpu_s: float) -> int:
        import json
        import socket
        msg = {"op": "fork", "home": str(home), "env": _env(home), "cpu_s": int(cpu_s)}
        socket.send_fds(self.ctl, [json.dumps(msg).encode()], list(fds))
        return int(json.loads(self._line())["pid"])

    def exit_code(self, pid: int):
        import json
        try:
            self.ctl.sendall(json.dumps({"op": "status", "pid": pid}).encode())
            return json.loads(self._line())["code"]
        except (OSError, EOFError, ValueError):
            return None

    def kill(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.proc.wait()
        self.ctl.close()


_ZYGOTE: list = []


def _zygote() -> _Zygote:
    if not _ZYGOTE or not _ZYGOTE[0].alive():
        if _ZYGOTE:
            _ZYGOTE.pop().kill()
        _ZYGOTE.append(_Zygote())
    return _ZYGOTE[0]


class _Process:
    """One worker: forked by the zygote into a folder of its own, waiting for its part."""

    def __init__(self, cpu_s: float = 3600, problem: int = 0):
        self.user = sandbox_user()
        _SERIAL[0] += 1
        # An unguessable name: the sandbox root cannot be listed, so no worker finds another's.
        self.folder = _root() / f"w{_SERIAL[0]}-{secrets.token_hex(8)}"
        self.home, self.code = self.folder / "home", self.folder / "code"
        for d in (self.folder, self.home, self.code):
            d.mkdir()
        os.chmod(self.folder, 0o711)
        os.chmod(self.code, 0o755)
        os.chmod(self.home, 0o700)
        _own(self.home, self.user)
        self.zygote, self.popen = None, None
        r1, w1 = os.pipe()   # trusted -> worker
        r2, w2 = os.pipe()   # worker -> trusted
        try:
            if MODE == "spawn":
                self.popen = subprocess.Popen(
                    [sys.executable, "-I", "-u", "-B", str(_root() / "runtime" / "sandbox.py"),
                     str(r1), str(w2), str(problem)],
                    pass_fds=(r1, w2), cwd=self.home, env=_env(self.home), stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                    preexec_fn=_limits(cpu_s, self.user))
                self.pid = self.popen.pid
            else:
                self.zygote = _zygote()
                self.pid = self.zygote.fork(self.home, (r1, w2), cpu_s)
        finally:
            os.close(r1)
            os.close(w2)
        self.tx, self.rx = w1, r2
        self.ready = False
        self._code = None

    @property
    def log(self) -> bytearray:
        return self.zygote.log if self.zygote else bytearray()

    def _exit_code(self):
        if self.popen is not None:
            try:
                return self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                return None
        return self.zygote.exit_code(self.pid)

    def alive(self) -> bool:
        if self.popen is not None:
            return self.popen.poll() is None
        try:
            state = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return False
        return state not in ("Z", "X")

    def read(self, deadline: float, limit: int = sandbox.MAX_FRAME) -> bytes:
        """One frame from the worker, or raise TimeoutError / EOFError."""
        head = self._read_exact(8, deadline)
        (n,) = struct.unpack(">Q", head)
        if n > limit:
            raise EOFError(f"the worker sent a message of {n} bytes (more than {limit})")
        return self._read_exact(n, deadline)

    def _read_exact(self, n: int, deadline: float) -> bytes:
        chunks, left = [], n
        while left:
            timeout = deadline - time.monotonic()
            if timeout <= 0:
                raise TimeoutError
            ready, _, _ = select.select([self.rx], [], [], min(timeout, 1.0))
            if not ready:
                continue
            chunk = os.read(self.rx, min(left, 1 << 20))
            if not chunk:
                raise EOFError("the worker closed its pipe")
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)

    def send(self, obj) -> None:
        try:
            sandbox.send_frame(self.tx, pickle.dumps(obj))
        except (BrokenPipeError, OSError) as exc:
            raise EOFError(f"the worker is gone ({exc})") from None

    def wait_ready(self, deadline: float) -> None:
        if not self.ready:
            if self.read(deadline, 16) != b"ready":
                raise EOFError("the worker did not start properly")
            self.ready = True

    def kill(self) -> None:
        for fd in (self.tx, self.rx):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            os.killpg(self.pid, signal.SIGKILL)  # the worker and all it started
        except (ProcessLookupError, PermissionError):
            pass
        if self._code is None:
            self._code = self._exit_code()  # reaps it
        if self.user is not None:
            _remove_user_files(self.user.pw_uid)
        shutil.rmtree(self.folder, ignore_errors=True)

    def exit_reason(self) -> str:
        deadline = time.monotonic() + 5
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        rc = self._code = self._exit_code()
        if rc is None:
            return "ended"
        if rc < 0:
            sig = signal.Signals(-rc).name if -rc in signal.Signals._value2member_map_ else str(-rc)
            return {"SIGKILL": "killed (a memory limit, or a signal)", "SIGXCPU": "stopped at its CPU-time limit",
                    "SIGXFSZ": "stopped at its file-size limit", "SIGSEGV": "crashed (segmentation fault)",
                    "SIGABRT": "aborted (an error inside TensorFlow, or out of memory)",
                    "SIGBUS": "crashed (bus error)"}.get(sig, f"ended by signal {sig}")
        return (f"ended with exit status {rc} (the code under test called exit / os._exit, or "
                "crashed)")


class Worker:
    """The worker of one handout part for one kit root (see kit.worker)."""

    def __init__(self, part: str):
        self.part = part
        self.problem = int(part.partition(".")[0])
        self.kit_root = kit.KIT_ROOT
        self.budget = time_limit(part)
        self.spent = 0.0
        self.printed = ""
        self._proc: _Process | None = None
        self._dirs = 0
        self._local = None

    # -- the folder the test shares with the worker
    @property
    def dir(self) -> Path:
        if MODE == "inprocess":
            if self._local is None:
                self._call_here("sandbox", "workdir", (), {})
            return Path(self._local[0]["home"])
        return self._ensure().home

    def new_dir(self, name: str = "data") -> Path:
        self._dirs += 1
        path = self.dir / f"{name}-{self._dirs}"
        path.mkdir(parents=True)
        if self._proc is not None:
            _own(path, self._proc.user)
        return path

    def share(self, path: Path) -> Path:
        """Give files the test wrote under w.dir to the worker (it may then change them; by
        default the worker may read them only)."""
        if MODE != "inprocess":
            own_tree(Path(path), self._ensure().user)
        return Path(path)

    # -- calls
    def call(self, fn, *args, **kwargs):
        module, name = fn.__module__, fn.__qualname__
        if "." in name or name.startswith("<"):
            raise ValueError(f"kit.worker().call needs a top-level function of a probe module, not {name}")
        if MODE == "inprocess":
            return self._answer(self._call_here(module, name, args, kwargs))
        left = self.budget - self.spent
        if left <= 0:
            raise WorkerFailed(f"part {self.part}'s time budget ({self.budget:g} s for all its tests, "
                               "tests/points.toml [time_limits]) is used up: this test was not run")
        # Files the test writes into w.dir stay the grader's: the worker may read them (their
        # mode is 644), not change them; w.share(path) gives them away where a test needs it.
        proc = self._ensure()
        t0 = time.monotonic()
        deadline = t0 + left
        try:
            proc.send({"op": "call", "module": module, "function": name, "args": args, "kwargs": kwargs})
            frame = proc.read(deadline)
        except TimeoutError:
            self.spent = self.budget
            self._stop()
            raise WorkerFailed(f"the code under test ran past part {self.part}'s time limit "
                               f"({self.budget:g} s for all of its tests) and was stopped (an endless "
                               "loop, or far too slow)") from None
        except EOFError:
            self.spent += time.monotonic() - t0
            reason = proc.exit_reason()
            self._stop()
            raise WorkerFailed(f"the worker process running the code under test {reason} during "
                               "this test") from None
        self.spent += time.monotonic() - t0
        return self._answer(frame)

    def _call_here(self, module, name, args, kwargs) -> bytes:
        """The "inprocess" mode: the probe runs in this process (no isolation, no limits)."""
        if self._local is None:
            folder = Path(tempfile.mkdtemp(prefix="kit-inprocess-"))
            atexit.register(shutil.rmtree, folder, True)
            proc = argparse_namespace(code=folder / "code", home=folder / "home", user=None)
            proc.code.mkdir()
            proc.home.mkdir()
            self._local = (self._config(proc), {})
            self._local[0]["support"] = str(kit.REPO_ROOT / "tests")
        config, modules = self._local
        cwd = os.getcwd()
        os.chdir(config["home"])
        try:
            with sandbox.in_process(config, modules):
                return sandbox.handle({"module": module, "function": name, "args": args, "kwargs": kwargs})
        finally:
            os.chdir(cwd)

    def _answer(self, frame: bytes):
        try:
            (m,) = struct.unpack_from(">Q", frame, 0)
            meta, body = sandbox.decode(frame[8:8 + m]), sandbox.decode(frame[8 + m:])
        except Exception as exc:  # the bytes are the code's own: never trust them further
            self._stop()
            raise WorkerFailed(f"the worker's answer could not be read ({type(exc).__name__}: {exc})") from None
        if not isinstance(meta, dict) or not isinstance(body, dict):
            self._stop()
            raise WorkerFailed("the worker's answer is malformed")
        self.printed = meta.get("printed", "") if isinstance(meta.get("printed"), str) else ""
        if self.printed:  # as if printed here: pytest shows it with a failure, or live with -s
            sys.stdout.write(self.printed)
        for entry in meta.get("accessed") or ():
            if isinstance(entry, list) and len(entry) == 3:
                kit._log_access(int(entry[0]), str(entry[1]), "kit", entry[2])
        if body.get("ok"):
            return body.get("value")
        if "codec" in body:
            raise WorkerFailed(f"the probe returned a value that cannot leave the worker: {body['codec']}")
        raise _raised(body.get("error") or {})

    # -- life cycle
    def _ensure(self) -> _Process:
        if self._proc is not None and self._proc.alive():
            return self._proc
        self._proc = None
        # One worker at a time: another part's worker (its folder holds the reference's regions
        # of this part) is stopped and its folder removed before this one starts, so no code can
        # reach it (through /proc/<pid>/cwd, say, or TensorFlow's own file reads).
        for other in _WORKERS.values():
            if other is not self:
                other.stop()
        try:
            if MODE == "fork":
                _zygote()  # its one start per run is the grader's, not the part's
        except (OSError, EOFError) as exc:
            raise WorkerFailed(f"the worker processes could not start ({exc})") from None
        t0 = time.monotonic()
        try:
            proc = _Process(cpu_s=max(60, self.budget - self.spent) * (os.cpu_count() or 1) + 30,
                            problem=self.problem)
        except (OSError, EOFError) as exc:
            raise WorkerFailed(f"the worker process for part {self.part} could not start ({exc})") from None
        try:
            config = self._config(proc)
            proc.wait_ready(t0 + START_TIMEOUT)
            proc.send(config)
        except (TimeoutError, EOFError) as exc:
            log = bytes(proc.log[-2000:]).decode("utf-8", "replace")
            proc.kill()
            raise WorkerFailed(f"the worker process for part {self.part} could not start ({exc}); "
                               f"its output:\n{log}") from None
        # The start counts against the part's budget (a fork: a fraction of a second).
        self.spent += time.monotonic() - t0
        self._proc = proc
        return proc

    def _config(self, proc: _Process) -> dict:
        problem, code, home = self.problem, proc.code, proc.home
        for p in home.iterdir():  # a waiting process's folder starts empty (nothing planted)
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        support = code / "support"
        src = kit.REPO_ROOT / "tests" / f"problem_{problem}"
        (support / f"problem_{problem}").mkdir(parents=True)
        for f in src.glob("*.py"):
            if not f.name.startswith("test_") and f.name != "conftest.py":
                shutil.copy2(f, support / f"problem_{problem}" / f.name)
        for f in (kit.REPO_ROOT / "tests" / "tools").glob("probes_*.py"):  # the harness's own tests
            (support / "tools").mkdir(exist_ok=True)
            shutil.copy2(f, support / "tools" / f.name)
        (home / f"Problem_{problem}").mkdir(exist_ok=True)
        _own(home / f"Problem_{problem}", proc.user)
        given, graded = {}, {}
        gdir = code / f"Problem_{problem}" / "given"
        gdir.mkdir(parents=True)
        for name in sorted(kit.GIVEN[problem]):
            path = kit.REPO_ROOT / f"Problem_{problem}" / f"{name}.py"
            if path.is_file():
                shutil.copy2(path, gdir / path.name)
                given[name] = {"path": str(gdir / path.name), "imports": kit._sibling_imports(path, problem),
                               "file_as": str(home / f"Problem_{problem}" / path.name)}
        e2e = set(kit.load_points_e2e())
        for name in sorted(kit.GRADED[problem]):
            graded[name] = {}
            rel = f"Problem_{problem}/{name}.py"
            sub_path = self.kit_root / rel
            if not sub_path.is_file():
                missing = {"missing": f"{rel} is missing from the kit under test: hand in your {rel}"}
                graded[name] = {"part": missing, "whole": missing}
                continue
            sub_text = sub_path.read_text(encoding="utf-8", errors="replace")
            variants = {"whole": (sub_text, None)}
            if self.part in e2e:
                variants["part"] = (sub_text, None)
            else:
                variants["part"] = kit.splice_for_part(problem, name, self.part, sub_text)
            for variant, (text, origin) in variants.items():
                vdir = code / f"Problem_{problem}" / variant
                vdir.mkdir(parents=True, exist_ok=True)
                path = vdir / f"{name}.py"
                path.write_text(text, encoding="utf-8")
                graded[name][variant] = {"path": str(path), "shown": rel, "origin": origin,
                                         "imports": kit._sibling_imports(path, problem),
                                         "file_as": str(home / rel)}
        for p in code.rglob("*"):
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        return {"problem": problem, "part": self.part, "home": str(home), "support": str(support),
                "given": given, "graded": graded, "deny_read": _deny_read() + [str(_root())],
                "allow_read": _allow_read() + [str(code), str(_root() / "runtime")],
                "allow_write": [str(home)]}

    def _stop(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc = None

    def stop(self) -> None:
        if self._proc is not None and self._proc.alive():
            try:
                self._proc.send({"op": "stop"})
                deadline = time.monotonic() + 2
                while self._proc.alive() and time.monotonic() < deadline:
                    time.sleep(0.02)
            except (EOFError, subprocess.TimeoutExpired):
                pass
        self._stop()


def argparse_namespace(**kw):
    import argparse
    return argparse.Namespace(**kw)


def time_limit(part: str) -> float:
    """Seconds of worker time for all of a part's tests in one run: tests/points.toml
    [time_limits], its "default" for the other parts; $KIT_TIME_LIMIT_DEFAULT (grade.py
    --time-limit-per-part) replaces that default."""
    limits = kit.load_points_table().get("time_limits", {})
    default = float(os.environ.get("KIT_TIME_LIMIT_DEFAULT") or limits.get("default", DEFAULT_BUDGET))
    return float(limits.get(part, default))


def worker(part: str) -> Worker:
    key = (str(kit.KIT_ROOT), part)
    if key not in _WORKERS:
        _WORKERS[key] = Worker(part)
    return _WORKERS[key]


def stop_all(everything: bool = False) -> None:
    """Stop every worker (the gate calls this between submissions); with everything=True (at
    exit) the zygote too, this run's leftover processes, and the sandbox folder."""
    for w in list(_WORKERS.values()):
        w.stop()
    _WORKERS.clear()
    if everything:
        while _ZYGOTE:
            _ZYGOTE.pop().kill()
        user = sandbox_user()
        if user is not None:
            _kill_user(user.pw_uid)  # anything this run's workers left running
        global _ROOT
        if _ROOT is not None:
            shutil.rmtree(_ROOT, ignore_errors=True)
            _ROOT = None
