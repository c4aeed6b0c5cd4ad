"""The trusted side of the sandbox: one worker process per handout part, and calls into it.

    w = kit.worker("1.ii")                          # this run's worker of part 1.ii
    value = w.call(probes_p1.call_output, W, b, x)  # runs in the worker; values come back
    w.printed, w.dir, w.new_dir("train")

The trusted pytest process (tests, reference, results) never runs submission code. Each handout
part gets a worker process of its own (per kit root), started on first use from a fresh folder:

    <sandbox root>/runtime/grader/sandbox/*.py  the worker runtime (read-only for the worker)
    <sandbox root>/w<N>/code/                   what the worker may import (read-only for it):
        Problem_<n>/part/<graded>.py            the submission's regions of the part, the
                                                reference's other regions (regions.splice)
        Problem_<n>/whole/<graded>.py           the submission's files as handed in
        Problem_<n>/{part,whole}/<own>.py       the student's own modules, beside either
        Problem_<n>/given/<given>.py            the kit's given files
        support/problem_<n>/*.py                probe modules and test helpers (no tests)
    <sandbox root>/w<N>/home/                   its cwd, HOME and TMPDIR: the only place it writes
    <sandbox root>/w<N>/data/<name>-<k>/        the test's files for it (w.new_dir): root's, read-only
                                                for the worker; a folder lent with writable=True is
                                                the worker's during each call only

Only one worker is alive at a time. The policy (user, limits, clean-up) is in policy.py.
"""
from __future__ import annotations

import atexit
import builtins
import io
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
import types
from pathlib import Path

from grader import layout, loading, points, run, source
from grader.sandbox import accounts, codec, limits, runtime, shield, userfiles

# What a worker imports of the grader: the runtime and the modules it needs, nothing else.
RUNTIME_FILES = ["grader/__init__.py", "grader/sandbox/__init__.py", "grader/sandbox/runtime.py",
                 "grader/sandbox/codec.py", "grader/sandbox/guard.py", "grader/sandbox/messages.py",
                 "grader/sandbox/modules.py", "grader/sandbox/walls.py", "tests/hints.py"]
# Probe modules of the grader's own tests, put beside each worker's probes.
EXTRA_PROBES = sorted((layout.REPO_ROOT / "dev" / "tests").glob("probes_*.py"))

START_TIMEOUT = 120.0     # a worker that is not ready after this long is not coming
LOG_LIMIT = 256 * 1024    # the worker's raw stdout/stderr kept for the grader
# What the trusted side takes of an answer, whatever the worker claims: its own caps
# (runtime.PRINT_LIMIT, the error record's cuts) are the submission's to change.
ANSWER_LIMIT = codec.MAX_FRAME   # one answer in all (a value's arrays travel as .npy blobs)
TEXT_LIMIT = 16 << 20            # its JSON parts: a value's structure and strings, an error's record
PRINTED_LIMIT = 1 << 20          # printed text kept per call: the rest is read and dropped
MESSAGE_LIMIT, FRAME_LIMIT, FRAMES, HINT_LIMIT = 20000, 2000, 30, 1000   # an error record's fields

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
        # The record is the worker's: every field checked and cut here.
        self.type_name = _cut(record.get("type"), 100) or "Exception"
        self.message = _cut(record.get("message"), MESSAGE_LIMIT)
        frames = record.get("frames")
        self.frames = [_cut(f, FRAME_LIMIT) for f in frames[-FRAMES:]] if isinstance(frames, list) else []
        self.hint = _cut(record.get("hint"), HINT_LIMIT) or None
        self.import_error = record.get("import_error") is True
        super().__init__(self.message)

    def __str__(self):
        return self.message if self.import_error else f"{self.type_name}: {self.message}"


class WorkerFailed(Exception):
    """The worker was stopped (time budget) or ended (exit, crash, a limit) during a call."""


class _Refused(Exception):
    """An answer over the trusted side's caps, or malformed: the call fails, the worker stops."""


def _cut(text, limit: int) -> str:
    text = text if isinstance(text, str) else ""
    if len(text) <= limit:
        return text
    return text[:limit] + f"\n[... {len(text) - limit} more characters left out by the grader ...]"


_SAFE_BUILTINS = ("ArithmeticError", "AssertionError", "AttributeError", "BufferError", "EOFError",
                  "FileNotFoundError", "FloatingPointError", "ImportError", "IndexError", "KeyError",
                  "LookupError", "MemoryError", "ModuleNotFoundError", "NameError",
                  "NotImplementedError", "OSError", "OverflowError", "PermissionError",
                  "RecursionError", "RuntimeError", "StopIteration", "TypeError", "UnboundLocalError",
                  "ValueError", "ZeroDivisionError")
_ERROR_CLASSES: dict[str, type] = {}


def _raised(record) -> SubmissionRaised:
    record = record if isinstance(record, dict) else {}
    name = record.get("type", "")
    base = getattr(builtins, name, None) if name in _SAFE_BUILTINS and record.get("module") == "builtins" else None
    if base is None:
        return SubmissionRaised(record)
    if name not in _ERROR_CLASSES:
        _ERROR_CLASSES[name] = type(f"Submission{name}", (SubmissionRaised, base), {})
    return _ERROR_CLASSES[name](record)


def _split_answer(read, n: int) -> tuple[bytes, str, bytes]:
    """(meta, printed text, payload) of an answer frame of n bytes (runtime.handle's layout: a
    length and bytes for each), read with read(k) piece by piece: the printed text is cut to
    PRINTED_LIMIT as it comes (the rest read and dropped), a JSON part over TEXT_LIMIT is refused
    before it is read, so no answer costs more memory than its arrays."""
    left = n

    def length(what: str, cap: int) -> int:
        nonlocal left
        if left < 8:
            raise _Refused("a malformed answer")
        (k,) = struct.unpack(">Q", read(8))
        left -= 8
        if k > left:
            raise _Refused("a malformed answer")
        if k > cap:
            raise _Refused(f"{what} of {k} bytes (the grader takes at most {cap})")
        return k

    def take(k: int) -> bytes:
        nonlocal left
        data = read(k)
        if len(data) != k:
            raise _Refused("a malformed answer")
        left -= k
        return data

    meta = take(length("a record of what the call used", TEXT_LIMIT))
    size = length("printed text", left)
    kept, dropped = take(min(size, PRINTED_LIMIT)), max(0, size - PRINTED_LIMIT)
    rest = dropped
    while rest:
        rest -= len(take(min(rest, 1 << 20)))
    printed = kept.decode("utf-8", "replace")
    if dropped:
        printed += f"\n[... {dropped} more bytes of printed output left out by the grader ...]"
    # The payload: its JSON part (codec.encode's first length) capped, then its arrays.
    head = length("an answer's text (its structure, strings or error message)", TEXT_LIMIT)
    payload = struct.pack(">Q", head) + take(head) + take(left)
    return meta, printed, payload


# ---- the sandbox: root folder, user, policy ---------------------------------------------------

def _siblings(text: str, problem: int, helpers=()) -> list[str]:
    return source.imports(text, set(layout.GRADED[problem]) | set(layout.GIVEN[problem]) | set(helpers))


def runtime_command(*args: str) -> list[str]:
    """The command line that starts the worker runtime copied into the sandbox root."""
    launch = "import sys; sys.path.insert(0, sys.argv[1]); from grader.sandbox import runtime; runtime.cli(sys.argv[2:])"
    return [sys.executable, "-I", "-u", "-B", "-c", launch, str(root() / "runtime"), *args]


def root() -> Path:
    """This run's sandbox root (made on first use): the runtime and the workers' folders."""
    global _ROOT
    if _ROOT is None:
        base = os.environ.get("KIT_SANDBOX_ROOT")
        user = accounts.sandbox_user()
        _ROOT = Path(tempfile.mkdtemp(prefix="kit-sandbox-", dir=base))
        # This grading's worker user may pass through, not list; no other student user may pass.
        userfiles.own_group(_ROOT, user)
        runtime = _ROOT / "runtime"
        runtime.mkdir()
        # The runtime's own modules, as a package of their own (the rest of grader/ stays out).
        for rel in RUNTIME_FILES:
            (runtime / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(layout.REPO_ROOT / rel, runtime / rel)
        for p in [runtime, *runtime.rglob("*")]:
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        if user is not None:
            shield.harden_repository()
        if not _ATEXIT:
            atexit.register(stop_all, True)
            _ATEXIT.append(True)
    return _ROOT


# ---- one worker process -----------------------------------------------------------------------

class _Zygote:
    """The runtime started with --zygote: the libraries imported once, a worker forked per part."""

    def __init__(self):
        import socket
        self.user = accounts.sandbox_user()
        owned = self.user and shield.owned_kit_path(self.user)
        if owned:
            raise EOFError(owned)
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
        msg = {"op": "fork", "home": str(home), "env": limits.env(home), "cpu_s": int(cpu_s)}
        if self.user is not None:
            msg.update(uid=self.user.pw_uid, gid=self.user.pw_gid, nproc=limits.PROCESSES,
                       keep=shield.keep_paths(root()))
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

    def read(self, clock: "limits.Clock", limit: int = codec.MAX_FRAME) -> bytes:
        """One frame from the worker, or raise TimeoutError (the clock expired) / EOFError."""
        head = self._read_exact(8, clock)
        (n,) = struct.unpack(">Q", head)
        if n > limit:
            raise EOFError(f"the worker sent a message of {n} bytes (more than {limit})")
        return self._read_exact(n, clock)

    def read_answer(self, clock: "limits.Clock") -> tuple[bytes, str, bytes]:
        """One answer frame, read in pieces (_split_answer); TimeoutError / EOFError / _Refused."""
        (n,) = struct.unpack(">Q", self._read_exact(8, clock))
        if n > ANSWER_LIMIT:
            raise _Refused(f"an answer of {n} bytes (the grader takes at most {ANSWER_LIMIT})")
        return _split_answer(lambda k: self._read_exact(k, clock), n)

    def _read_exact(self, n: int, clock: "limits.Clock") -> bytes:
        chunks, left = [], n
        while left:
            if clock.expired():
                raise TimeoutError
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


class Worker:
    """The worker of one handout part for one kit root (see kit.worker)."""

    def __init__(self, part: str):
        self.part = part
        self.problem = int(part.partition(".")[0])
        self.kit_root = run.KIT_ROOT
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

    def new_dir(self, name: str = "data", writable: bool = False) -> Path:
        """A fresh folder for the files a test hands the worker: the grader's, which the worker
        may read, not change. writable=True lends it to the worker during each call (retrain()
        writes trained_models/ there); between calls it is the grader's again, links and hard
        links the code left there removed (userfiles.reclaim_tree), so the test reads and writes
        there as usual."""
        self._dirs += 1
        if MODE == "inprocess":
            path = self.dir / f"{name}-{self._dirs}"
            path.mkdir(parents=True)
            return path
        proc = self._ensure()
        path = proc.data / f"{name}-{self._dirs}"
        path.mkdir()
        os.chmod(path, 0o755)
        if writable:
            proc.lent.append(path)
        return path

    # -- calls
    def call(self, fn, *args, **kwargs):
        module, name = fn.__module__, fn.__qualname__
        if "." in name or name.startswith("<"):
            raise ValueError(f"kit.worker().call needs a top-level function of a probe module, not {name}")
        if MODE == "inprocess":
            frame = self._call_here(module, name, args, kwargs)
            try:
                answer = _split_answer(io.BytesIO(frame).read, len(frame))
            except _Refused as exc:
                raise WorkerFailed(f"the answer was refused: {exc}") from None
            return self._answer(*answer)
        left = self.budget - self.spent
        if left <= 0:
            raise WorkerFailed(f"part {self.part}'s time budget ({self.budget:g} s for all its tests, "
                               "tests/points.toml [time_limits]) is used up: this test was not run")
        proc = self._ensure()
        # The budget counts the worker's CPU time (at most the wall time): a loaded machine
        # slows correct code down without using it up; a hang still ends (limits.Clock).
        clock = limits.Clock(proc.pid, left)
        for path in proc.lent:
            userfiles.own_tree(path, proc.user)
        try:
            proc.send({"op": "call", "module": module, "function": name, "args": args, "kwargs": kwargs})
            answer = proc.read_answer(clock)
        except _Refused as exc:
            self.spent += clock.charged()
            self._stop()
            raise WorkerFailed(f"the worker's answer was refused: {exc}; the worker was stopped (print "
                               "less, return smaller values)") from None
        except TimeoutError:
            self.spent = self.budget
            self._stop()
            raise WorkerFailed(f"the code under test ran past part {self.part}'s time limit "
                               f"({self.budget:g} s for all of its tests) and was stopped (an endless "
                               "loop, or far too slow)") from None
        except EOFError:
            self.spent += clock.charged()
            reason = proc.exit_reason()
            self._stop()
            raise WorkerFailed(f"{reason} during this test") from None
        finally:
            if self._proc is proc and proc.user is not None:
                for path in proc.lent:   # the grader's again before the test looks at it
                    userfiles.reclaim_tree(path)
        self.spent += clock.charged()
        return self._answer(*answer)

    def _call_here(self, module, name, args, kwargs) -> bytes:
        """The "inprocess" mode: the probe runs in this process (no isolation, no limits)."""
        if self._local is None:
            folder = Path(tempfile.mkdtemp(prefix="kit-inprocess-"))
            atexit.register(shutil.rmtree, folder, True)
            proc = types.SimpleNamespace(code=folder / "code", home=folder / "home", data=folder / "home",
                                         user=None)
            proc.code.mkdir()
            proc.home.mkdir()
            self._local = (self._config(proc), {})
            self._local[0]["support"] = str(layout.TESTS)
        config, modules = self._local
        cwd = os.getcwd()
        os.chdir(config["home"])
        try:
            with runtime.in_process(config, modules):
                return runtime.handle({"module": module, "function": name, "args": args, "kwargs": kwargs})
        finally:
            os.chdir(cwd)

    def _answer(self, meta: bytes, printed: str, payload: bytes):
        try:
            meta, body = codec.decode(meta), codec.decode(payload)
        except Exception as exc:  # the bytes are the code's own: never trust them further
            self._stop()
            raise WorkerFailed(f"the worker's answer could not be read ({type(exc).__name__}: {exc})") from None
        if not isinstance(meta, dict) or not isinstance(body, dict):
            self._stop()
            raise WorkerFailed("the worker's answer is malformed")
        self.printed = printed
        if self.printed:  # as if printed here: pytest shows it with a failure, or live with -s
            sys.stdout.write(self.printed)
        for entry in meta.get("accessed") or ():
            if isinstance(entry, list) and len(entry) == 3:
                run.log_access(int(entry[0]), str(entry[1]), entry[2])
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
        lock_user(accounts.sandbox_user())  # waiting for another grading is not the part's time
        t0 = time.monotonic()
        try:
            proc = _Process(cpu_s=max(60, self.budget - self.spent) * (os.cpu_count() or 1) + 30,
                            problem=self.problem)
        except (OSError, EOFError) as exc:
            raise WorkerFailed(f"the worker process for part {self.part} could not start ({exc})") from None
        try:
            config = self._config(proc)
            proc.wait_ready(limits.Clock(None, START_TIMEOUT))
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
        src = layout.TESTS / f"problem_{problem}"
        (support / f"problem_{problem}").mkdir(parents=True)
        for f in src.glob("*.py"):
            if not f.name.startswith("test_") and f.name != "conftest.py":
                shutil.copy2(f, support / f"problem_{problem}" / f.name)
        for f in EXTRA_PROBES:  # probes of the grader's own tests (dev/tests)
            shutil.copy2(f, support / f.name)
        (home / f"Problem_{problem}").mkdir(exist_ok=True)
        userfiles.own(home / f"Problem_{problem}", proc.user)
        given, graded = {}, {}
        gdir = code / f"Problem_{problem}" / "given"
        gdir.mkdir(parents=True)
        for name in sorted(layout.GIVEN[problem]):
            path = layout.REPO_ROOT / layout.rel_path(problem, name)
            if path.is_file():
                shutil.copy2(path, gdir / path.name)
                given[name] = {"path": str(gdir / path.name), "imports": _siblings(source.read(path), problem),
                               "file_as": str(home / f"Problem_{problem}" / path.name)}
        e2e = set(points.e2e_labels())
        # The student's own modules go beside the graded files, in both variants' folders: the
        # graded file imports them as `import critic_net`, as it does beside it in the kit.
        own = {name: source.read(path) for name, path in layout.helper_files(self.kit_root, problem).items()}
        helpers = {}
        for name, text in sorted(own.items()):
            helpers[name] = {}
            for variant in ("part", "whole"):
                vdir = code / f"Problem_{problem}" / variant
                vdir.mkdir(parents=True, exist_ok=True)
                (vdir / f"{name}.py").write_text(text, encoding="utf-8")
                helpers[name][variant] = {"path": str(vdir / f"{name}.py"), "shown": f"Problem_{problem}/{name}.py",
                                          "origin": None, "imports": _siblings(text, problem, own),
                                          "file_as": str(home / f"Problem_{problem}" / f"{name}.py")}
        for name in sorted(layout.GRADED[problem]):
            graded[name] = {}
            rel = f"Problem_{problem}/{name}.py"
            sub_path = self.kit_root / rel
            if not sub_path.is_file():
                missing = {"missing": f"{rel} is missing from the kit under test: hand in your {rel}"}
                graded[name] = {"part": missing, "whole": missing}
                continue
            sub_text = source.read(sub_path)
            variants = {"whole": (sub_text, None)}
            if self.part in e2e:
                variants["part"] = (sub_text, None)
            else:
                variants["part"] = loading.part_source(problem, name, self.part, sub_text)
            for variant, (text, origin) in variants.items():
                vdir = code / f"Problem_{problem}" / variant
                vdir.mkdir(parents=True, exist_ok=True)
                path = vdir / f"{name}.py"
                path.write_text(text, encoding="utf-8")
                graded[name][variant] = {"path": str(path), "shown": rel, "origin": origin,
                                         "imports": _siblings(text, problem, own),
                                         "file_as": str(home / rel)}
        for p in code.rglob("*"):
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        return {"problem": problem, "part": self.part, "home": str(home), "support": str(support),
                "given": given, "graded": graded, "helpers": helpers, "deny_read": shield.deny_read() + [str(root())],
                "allow_read": shield.allow_read() + [str(code), str(root() / "runtime")],
                "allow_write": [str(home), str(proc.data)]}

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


def time_limit(part: str) -> float:
    """Seconds of worker time for all of a part's tests in one run: tests/points.toml
    [time_limits]; $KIT_TIME_LIMIT_DEFAULT (grade --time-limit-per-part) replaces its default."""
    return points.time_limit(part, os.environ.get("KIT_TIME_LIMIT_DEFAULT") or None)


def worker(part: str) -> Worker:
    key = (str(run.KIT_ROOT), part)
    if key not in _WORKERS:
        _WORKERS[key] = Worker(part)
    return _WORKERS[key]


def lock_user(user) -> None:
    """One grading per student user at a time (accounts.user_lock): grade.py holds the lock for
    its whole grading ($KIT_SANDBOX_LOCKED in its pytest processes); a process of its own (plain
    pytest as root) holds it from its first worker or script to stop_all."""
    if user is not None and not os.environ.get("KIT_SANDBOX_LOCKED"):
        accounts.user_lock(user)


def stop_workers() -> None:
    """Stop every live worker (keeping the user's lock): before a script runs."""
    for w in list(_WORKERS.values()):
        w.stop()


def workers_alive() -> bool:
    return any(w._proc is not None for w in _WORKERS.values())


def holds_lock(user) -> bool:
    """Whether this process may clear the student user (kill all its processes, remove its
    files): only while this grading holds the user's lock, never another grading's user."""
    return bool(os.environ.get("KIT_SANDBOX_LOCKED")) or accounts.has_user_lock(user)


def stop_all(everything: bool = False) -> None:
    """Stop every worker (the gate calls this between submissions); with everything=True (at
    exit) the zygote too, this run's leftover processes, and the sandbox folder. Then the
    student user's lock is let go (where this process took it)."""
    for w in list(_WORKERS.values()):
        w.stop()
    _WORKERS.clear()
    user = accounts.sandbox_user()
    if user is not None and not os.environ.get("KIT_SANDBOX_LOCKED") and accounts.has_user_lock(user):
        accounts.kill_user(user.pw_uid)
        userfiles.remove_user_files(user.pw_uid)
        accounts.user_unlock(user)
    if everything:
        while _ZYGOTE:
            _ZYGOTE.pop().kill()
        user = accounts.sandbox_user()
        if user is not None and holds_lock(user):
            accounts.kill_user(user.pw_uid)  # anything this run's workers left running
            userfiles.remove_user_files(user.pw_uid)
        global _ROOT
        if _ROOT is not None:
            shutil.rmtree(_ROOT, ignore_errors=True)
            _ROOT = None
