"""Worker processes: the sandbox root with the worker runtime copied in, the zygote that imports
the libraries once and forks a worker per part (or a fresh interpreter per worker where forking
is unsafe), one worker process and its pipes, and the student user's lock."""
from __future__ import annotations

import atexit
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

from grader import layout, tripwire
from grader.sandbox import accounts, limits, shield, userfiles
from grader.sandbox.answers import ANSWER_LIMIT, Refused, split_answer
from grader.sandbox.worker import codec


# What a worker imports of the grader: the runtime and the modules it needs, nothing else.
RUNTIME_FILES = ["grader/__init__.py", "grader/sandbox/__init__.py",
                 *sorted(p.relative_to(layout.REPO_ROOT).as_posix()
                         for p in (layout.REPO_ROOT / "grader/sandbox/worker").glob("*.py")),
                 "tests/kitcore.py"]


START_TIMEOUT = 120.0     # a worker that is not ready after this long is not coming


LOG_LIMIT = 256 * 1024    # the worker's raw stdout/stderr kept for the grader


# How workers start: "fork" (Linux: forked from a zygote that imported TensorFlow once),
# "spawn" (a fresh interpreter per worker: macOS, where forking after TensorFlow is unsafe), or
# "inprocess" (Windows, which has neither fork nor fd passing: no isolation, for a student's own
# self-checks only; the grade command refuses to grade that way).
MODE = os.environ.get("KIT_SANDBOX") or (
    "inprocess" if os.name == "nt" else "fork" if sys.platform.startswith("linux") else "spawn")


_ROOT: Path | None = None


_ATEXIT: list = []


_SERIAL = [0]


def runtime_command(*args: str, at: Path | None = None) -> list[str]:
    """The command line that starts the worker runtime copied into the sandbox root (`at`, or
    this run's)."""
    launch = "import sys; sys.path.insert(0, sys.argv[1]); from grader.sandbox.worker import entry; entry.cli(sys.argv[2:])"
    return [sys.executable, "-I", "-u", "-B", "-c", launch, str((at or root()) / "runtime"), *args]


def make_root(base, user) -> Path:
    """A sandbox root in `base` with the worker runtime copied in (as a package of its own: the
    rest of grader/ stays out); `user` (this grading's worker user) may pass, not list."""
    made = Path(tempfile.mkdtemp(prefix="kit-sandbox-", dir=base))
    userfiles.own_group(made, user)
    copy = made / "runtime"
    copy.mkdir()
    for rel in RUNTIME_FILES:
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(layout.REPO_ROOT / rel, copy / rel)
    for p in [copy, *copy.rglob("*")]:
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    if tripwire.armed():  # the grader's own runtime copy (root's, read-only to workers)
        tripwire.forbid(allow=[copy])
    return made


def root() -> Path:
    """This run's sandbox root (made on first use, or the one the grading made for its
    preloaded start): the runtime and the workers' folders."""
    global _ROOT
    if _ROOT is None:
        user = accounts.sandbox_user()
        made = os.environ.pop("KIT_SANDBOX_MADE", None)
        _ROOT = Path(made) if made else make_root(os.environ.get("KIT_SANDBOX_ROOT"), user)
        if user is not None:
            shield.harden_repository()
        if not _ATEXIT:
            atexit.register(_stop_all)
            _ATEXIT.append(True)
    return _ROOT


# Run at exit before close(): client.stop_all, which stops the workers (and their user's files).
BEFORE_CLOSE: list = []


def _stop_all():
    for stop in BEFORE_CLOSE:
        stop()
    close()


def close() -> None:
    """Kill the zygote and remove this run's sandbox root (at exit, after the workers stopped)."""
    global _ROOT
    while _ZYGOTE:
        _ZYGOTE.pop().kill()
    user = accounts.sandbox_user()
    if user is not None and holds_lock(user):
        accounts.kill_user(user.pw_uid)  # anything this run's workers left running
        userfiles.remove_user_files(user.pw_uid)
    if _ROOT is not None:
        shutil.rmtree(_ROOT, ignore_errors=True)
        _ROOT = None


class _Zygote:
    """The runtime started with --zygote: the libraries imported once, a worker forked per part."""

    def __init__(self, adopt: str | None = None):
        import socket
        self.user = accounts.sandbox_user()
        owned = self.user and shield.owned_kit_path(self.user)
        if owned:
            raise EOFError(owned)
        if adopt:  # forked by this process's own start (entry.trusted_main): PID:CTL:LOG
            pid, ctl, log = (int(v) for v in adopt.split(":"))
            self.proc, self.ctl = _Child(pid), socket.socket(fileno=ctl)
            self.log, self._buffer = bytearray(), b""
            self._log_pipe = os.fdopen(log, "rb")
            threading.Thread(target=self._drain, daemon=True).start()
            self._ready()
            return
        self.folder = root() / f"zygote-{secrets.token_hex(8)}"
        self.folder.mkdir()
        os.chmod(self.folder, 0o700)
        # The zygote stays root's (it runs no submission code): a worker it forks switches to
        # the student user itself, so kill_user (every process of that user) never hits it.
        self.ctl, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.proc = subprocess.Popen(
                runtime_command("--zygote", str(theirs.fileno())),
                pass_fds=(theirs.fileno(),), cwd=self.folder, env=limits.env(self.folder),
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=limits.preexec(0, None))
        finally:
            theirs.close()
        self.log = bytearray()
        self._log_pipe = self.proc.stdout
        threading.Thread(target=self._drain, daemon=True).start()
        self._buffer = b""
        self._ready()

    def _ready(self) -> None:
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
        for chunk in iter(lambda: self._log_pipe.read(65536), b""):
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

    def fork(self, home: Path, fds, cpu_s: float, op: str = "fork", env: dict | None = None,
             keep=None, rules: str | None = None) -> int:
        """A child of the zygote as the student user, in `home` (its working folder): a worker
        serving the pipes `fds` (op "fork"), or the script that the rules file names, with `fds`
        its stdout and stderr (op "script"). Returns its pid."""
        import json
        import socket
        msg = {"op": op, "home": str(home), "env": env or limits.env(home), "cpu_s": int(cpu_s)}
        if rules is not None:
            msg["rules"] = rules
        if self.user is not None:
            msg.update(uid=self.user.pw_uid, gid=self.user.pw_gid, nproc=limits.PROCESSES,
                       keep=keep if keep is not None else shield.keep_paths(root()))
            if msg["keep"] is None:
                del msg["keep"]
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


class _Child:
    """A child process of this one that subprocess did not start (poll and wait as Popen's)."""

    def __init__(self, pid: int):
        self.pid, self.returncode = pid, None

    def poll(self):
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = -9
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired("zygote", timeout)
            time.sleep(0.02)
        return self.returncode


_ZYGOTE: list = []


def _own_child(adopt: str | None) -> str | None:
    """adopt (PID:CTL:LOG) where PID is a live child of this process (not of a parent that
    passed its environment on), else None."""
    try:
        return adopt if adopt and os.waitpid(int(adopt.split(":")[0]), os.WNOHANG) == (0, 0) else None
    except (ChildProcessError, ValueError):
        return None


def zygote() -> _Zygote:
    if not _ZYGOTE or not _ZYGOTE[0].alive():
        if _ZYGOTE:
            _ZYGOTE.pop().kill()
        # The zygote this process's start forked (once; a later one is started afresh).
        _ZYGOTE.append(_Zygote(_own_child(os.environ.pop("KIT_ZYGOTE", None))))
    return _ZYGOTE[0]


class ForkedScript:
    """A script run forked from the zygote, seen as subprocess.Popen is (poll, wait, returncode,
    pid): its exit status comes from the zygote, its parent."""

    def __init__(self, zygote: "_Zygote", pid: int):
        self.zygote, self.pid, self.returncode = zygote, pid, None

    def poll(self):
        if self.returncode is None and not limits.running(self.pid):
            code = self.zygote.exit_code(self.pid)
            self.returncode = -9 if code is None else code
        return self.returncode

    def wait(self):
        while self.poll() is None:
            time.sleep(0.05)
        return self.returncode


class DiskFull(Exception):
    """The worker's folders hold more than limits.DiskWatch allows (the message says what)."""


class WorkerProcess:
    """One worker: forked by the zygote into a folder of its own, waiting for its part."""

    def __init__(self, cpu_s: float = 3600, problem: int = 0):
        self.user = accounts.sandbox_user()
        lock_user(self.user)
        _SERIAL[0] += 1
        # An unguessable name: the sandbox root cannot be listed, so no worker finds another's.
        self.folder = root() / f"w{_SERIAL[0]}-{secrets.token_hex(8)}"
        self.home, self.code = self.folder / "home", self.folder / "code"
        # The test's files for the worker (Worker.new_dir) live beside home, in root's folders:
        # root never writes into a folder of the student user's (home, say), where the code could
        # plant a link under the name the test writes, or rename the folder and link it away.
        self.data = self.folder / "data"
        self.lent: list[Path] = []   # new_dir folders the worker may write in during a call
        for d in (self.folder, self.home, self.code, self.data):
            d.mkdir()
        os.chmod(self.folder, 0o711)
        os.chmod(self.code, 0o755)
        os.chmod(self.data, 0o711)
        os.chmod(self.home, 0o700)
        userfiles.own(self.home, self.user)
        self.zygote, self.popen = None, None
        r1, w1 = os.pipe()   # trusted -> worker
        r2, w2 = os.pipe()   # worker -> trusted
        try:
            if MODE == "spawn":
                self.popen = subprocess.Popen(
                    runtime_command(str(r1), str(w2), str(problem)),
                    pass_fds=(r1, w2), cwd=self.home, env=limits.env(self.home), stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                    preexec_fn=limits.preexec(cpu_s, self.user, keep=shield.keep_paths(root())))
                self.pid = self.popen.pid
            else:
                self.zygote = zygote()
                self.pid = self.zygote.fork(self.home, (r1, w2), cpu_s)
        finally:
            os.close(r1)
            os.close(w2)
        self.tx, self.rx = w1, r2
        self.ready = False
        self._code = None
        # home, and the folders lent to it during a call (the same list, filled later)
        self.disk = limits.DiskWatch([self.home])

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
        return limits.running(self.pid)

    def read(self, clock: "limits.Clock", limit: int = codec.MAX_FRAME) -> bytes:
        """One frame from the worker, or raise TimeoutError (the clock expired) / EOFError."""
        head = self._read_exact(8, clock)
        (n,) = struct.unpack(">Q", head)
        if n > limit:
            raise EOFError(f"the worker sent a message of {n} bytes (more than {limit})")
        return self._read_exact(n, clock)

    def read_answer(self, clock: "limits.Clock") -> tuple[bytes, str, bytes]:
        """One answer frame, read in pieces (split_answer); TimeoutError / EOFError / Refused."""
        (n,) = struct.unpack(">Q", self._read_exact(8, clock))
        if n > ANSWER_LIMIT:
            raise Refused(f"an answer of {n} bytes (the grader takes at most {ANSWER_LIMIT})")
        return split_answer(lambda k: self._read_exact(k, clock), n)

    def _read_exact(self, n: int, clock: "limits.Clock") -> bytes:
        chunks, left = [], n
        while left:
            if clock.expired():
                raise TimeoutError
            self.disk.folders[1:] = self.lent
            over = self.disk.over()
            if over:
                raise DiskFull(over)
            ready, _, _ = select.select([self.rx], [], [], 1.0)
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
            codec.send_frame(self.tx, pickle.dumps(obj))
        except (BrokenPipeError, OSError) as exc:
            raise EOFError(f"the worker is gone ({exc})") from None

    def wait_ready(self, clock: "limits.Clock") -> None:
        if not self.ready:
            if self.read(clock, 16) != b"ready":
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
        if self.user is not None and holds_lock(self.user):  # every process of the user, every file it left
            accounts.kill_user(self.user.pw_uid)
            userfiles.remove_user_files(self.user.pw_uid)
        shutil.rmtree(self.folder, ignore_errors=True)

    def exit_reason(self) -> str:
        deadline = time.monotonic() + 5
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        rc = self._code = self._exit_code()
        if rc is None:
            return "the worker process running the code under test ended"
        return limits.describe_exit(rc, "the worker process running the code under test")


def lock_user(user) -> None:
    """One grading per student user at a time (accounts.user_lock): the grade command holds the lock for
    its whole grading ($KIT_SANDBOX_LOCKED in its pytest processes); a process of its own (plain
    pytest as root) holds it from its first worker or script to stop_all."""
    if user is not None and not os.environ.get("KIT_SANDBOX_LOCKED"):
        accounts.user_lock(user)


def holds_lock(user) -> bool:
    """Whether this process may clear the student user (kill all its processes, remove its
    files): only while this grading holds the user's lock, never another grading's user."""
    return bool(os.environ.get("KIT_SANDBOX_LOCKED")) or accounts.has_user_lock(user)
