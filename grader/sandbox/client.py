"""The trusted side of the sandbox: one worker process per handout part, and calls into it.

    w = kit.worker("1.ii")                          # this run's worker of part 1.ii
    value = w.call(probes_p1.call_output, W, b, x)  # runs in the worker; values come back
    w.printed, w.dir, w.new_dir("train")

The trusted pytest process (tests, reference, results) never runs submission code. Each handout
part gets a worker process of its own (per kit root), started on first use from a fresh folder:

    <sandbox root>/runtime/grader/sandbox/worker/  the worker runtime (read-only for the worker)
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

Only one worker is alive at a time. Its user, limits and clean-up: accounts, limits, userfiles; its process: processes.
"""
from __future__ import annotations

import atexit
import io
import os
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

from grader import layout, loading, points, run, source
from grader.sandbox import accounts, limits, shield, userfiles
from grader.sandbox import processes
from grader.sandbox.answers import (FRAME_LIMIT, FRAMES, HINT_LIMIT, MESSAGE_LIMIT, PRINTED_LIMIT,  # noqa: F401
                                    Refused, SubmissionRaised, WorkerFailed, raised, split_answer)
from grader.sandbox.processes import (MODE, START_TIMEOUT, WorkerProcess, holds_lock, lock_user, root,  # noqa: F401
                                      runtime_command)
from grader.sandbox.worker import codec, runtime


# Probe modules of the grader's own tests, put beside each worker's probes.


_WORKERS: dict[tuple, "Worker"] = {}


def _siblings(text: str, problem: int, helpers=()) -> list[str]:
    return source.imports(text, set(layout.GRADED[problem]) | set(layout.GIVEN[problem]) | set(helpers))


_OWN: dict[tuple, dict] = {}


def _own_modules(kit_root: Path, problem: int) -> dict[str, tuple[str, list[str]]]:
    """The student's own modules of a problem (intake took only those the graded files import):
    name -> (text, its sibling imports), read and parsed once per grading, not per worker."""
    key = (str(kit_root), problem)
    if key not in _OWN:
        texts = {name: source.read(path) for name, path in layout.helper_files(kit_root, problem).items()}
        _OWN[key] = {name: (text, _siblings(text, problem, texts)) for name, text in texts.items()}
    return _OWN[key]


class Worker:
    """The worker of one handout part for one kit root (see kit.worker)."""

    def __init__(self, part: str):
        self.part = part
        self.problem = int(part.partition(".")[0])
        self.kit_root = run.KIT_ROOT
        self.budget = time_limit(part)
        self.spent = 0.0
        self.printed = ""
        self._proc: WorkerProcess | None = None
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
                answer = split_answer(io.BytesIO(frame).read, len(frame))
            except Refused as exc:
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
        except Refused as exc:
            self.spent += clock.charged()
            self._stop()
            raise WorkerFailed(f"the worker's answer was refused: {exc}; the worker was stopped (print "
                               "less, return smaller values)") from None
        except processes.DiskFull as exc:
            self.spent += clock.charged()
            limit = proc.disk.limits_text()
            self._stop()
            raise WorkerFailed(f"the code under test wrote {exc} into its folders (a worker may keep at "
                               f"most {limit}) and was stopped; its files were removed") from None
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
        raise raised(body.get("error") or {})

    # -- life cycle
    def _ensure(self) -> WorkerProcess:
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
                processes.zygote()  # its one start per run is the grader's, not the part's
        except (OSError, EOFError) as exc:
            raise WorkerFailed(f"the worker processes could not start ({exc})") from None
        lock_user(accounts.sandbox_user())  # waiting for another grading is not the part's time
        t0 = time.monotonic()
        try:
            proc = WorkerProcess(cpu_s=max(60, self.budget - self.spent) * (os.cpu_count() or 1) + 30,
                            problem=self.problem)
        except (OSError, EOFError) as exc:
            raise WorkerFailed(f"the worker process for part {self.part} could not start ({exc})") from None
        try:
            t_config = time.monotonic()
            config = self._config(proc)
            t0 += time.monotonic() - t_config  # laying out the files is the grader's time, not the part's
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

    def _config(self, proc: WorkerProcess) -> dict:
        problem, code, home = self.problem, proc.code, proc.home
        for p in home.iterdir():  # a waiting process's folder starts empty (nothing planted)
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        support = code / "support"
        src = layout.TESTS / f"problem_{problem}"
        (support / f"problem_{problem}").mkdir(parents=True)
        for f in src.glob("*.py"):
            if not f.name.startswith("test_") and f.name != "conftest.py":
                shutil.copy2(f, support / f"problem_{problem}" / f.name)
        for f in run.EXTRA_PROBES:  # probe modules a test suite registered (the grader's own)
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
        own = _own_modules(self.kit_root, problem)
        helpers = {}
        for name, (text, imports) in sorted(own.items()):
            helpers[name] = {}
            for variant in ("part", "whole"):
                vdir = code / f"Problem_{problem}" / variant
                vdir.mkdir(parents=True, exist_ok=True)
                (vdir / f"{name}.py").write_text(text, encoding="utf-8")
                helpers[name][variant] = {"path": str(vdir / f"{name}.py"), "shown": f"Problem_{problem}/{name}.py",
                                          "origin": None, "imports": imports,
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
            inner = layout.E2E_IN_GIVEN_CODE.get(self.part)
            if inner:
                variants["part"] = loading.given_code_source(problem, name, inner, sub_text)
            elif self.part in e2e:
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


def stop_workers() -> None:
    """Stop every live worker (keeping the user's lock): before a script runs."""
    for w in list(_WORKERS.values()):
        w.stop()


def workers_alive() -> bool:
    return any(w._proc is not None for w in _WORKERS.values())


def stop_all(everything: bool = False) -> None:
    """Stop every worker (the gate calls this between submissions); with everything=True (at
    exit) the zygote too, this run's leftover processes, and the sandbox folder. Then the
    student user's lock is let go (where this process took it)."""
    for w in list(_WORKERS.values()):
        w.stop()
    _WORKERS.clear()
    _OWN.clear()
    user = accounts.sandbox_user()
    if user is not None and not os.environ.get("KIT_SANDBOX_LOCKED") and accounts.has_user_lock(user):
        accounts.kill_user(user.pw_uid)
        userfiles.remove_user_files(user.pw_uid)
        accounts.user_unlock(user)
    if everything:
        processes.close()


processes.BEFORE_CLOSE.append(stop_all)
