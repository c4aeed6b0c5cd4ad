"""One problem's graded tests in a child pytest process: its environment and limits, the watchdog
that follows its events and stops it at a time limit, and the restart without the test that
killed it."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from grader.layout import REPO_ROOT, datasets_dir
from grader.pipes import CappedReader
from grader.sandbox import accounts, limits, userfiles
from grader.layout import SELECT


MAX_ATTEMPTS = 4                 # runs of one problem's tests (1 + restarts after a kill)


def read_events(path: Path, offset: int = 0) -> tuple[list[dict], int]:
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            data = f.read()
    except OSError:
        return [], offset
    end = data.rfind(b"\n") + 1               # a line still being written waits
    events = []
    for line in data[:end].splitlines():
        try:
            events.append(json.loads(line))
        except ValueError:
            pass
    return events, offset + end


def child_env(work: Path, events: Path, home: Path | None = None) -> dict:
    """A small, explicit environment: nothing of the grader's own environment leaks in."""
    home = home or work
    env = {
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(home),
        "TMPDIR": str(work), "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8",
        "PYTHONPATH": str(REPO_ROOT), "PYTHONDONTWRITEBYTECODE": "1", "PYTHONUNBUFFERED": "1",
        "GRADE_EVENTS": str(events), "KIT_DATASETS": str(datasets_dir()),
        "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy", "CUDA_VISIBLE_DEVICES": "",
        "TF_CPP_MIN_LOG_LEVEL": "2",
    }
    return env


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _harness_results(path: Path) -> dict:
    """The harness's --results-json, as {nodeid: {"outcome", "message", "points"?}}."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if isinstance(data, dict) and "tests" in data:
        data = data["tests"]
    if isinstance(data, list):
        data = {r.get("nodeid") or r.get("name"): r for r in data if isinstance(r, dict)}
    return {k: v for k, v in data.items() if isinstance(v, dict) and k}


def _combine(reports: list[dict]) -> tuple[str, str]:
    """Outcome of one test from its setup / call / teardown reports (as the harness does)."""
    outcome, message = None, ""
    for r in reports:
        if r["when"] == "setup" and r["outcome"] != "passed":
            return r["outcome"], r["message"]
        if r["when"] == "call":
            outcome, message = r["outcome"], r["message"]
        if r["when"] == "teardown" and r["outcome"] == "failed":
            return "failed", r["message"]
    return outcome or "failed", message


def _watch(proc, events_path: Path, watch: dict, clock: "_ProblemClock", opts, problem) -> tuple | None:
    """Follow the child's events until it ends or a time limit passes (then kill it).

    Returns None when the child ended by itself, else (kind, reason) with kind "test" (one
    test ran past the per-test limit) or "problem" (the problem's or the whole grading's limit).
    Limits follow limits.exceeded: CPU time, with a wall cap.
    """
    offset, test_wall0, test_cpu0 = 0, None, None
    costs = watch["costs"]
    costs.begin(proc.pid)
    while True:
        rc = proc.poll()
        new, offset = read_events(events_path, offset)
        for e in new:
            if e["event"] == "start":
                watch["current"], test_wall0, test_cpu0 = e["nodeid"], time.monotonic(), clock.cpu()
                costs.now_in(e["nodeid"])
            elif e["event"] == "report":
                watch["reports"].setdefault(e["nodeid"], []).append(e)
                if e["when"] == "teardown":
                    watch["current"] = None
                    costs.now_in("between and after tests")
            elif e["event"] == "finished":
                watch["finished"], watch["memory"] = True, e.get("memory_mib", {})
                watch["notes"] += [n for n in e.get("notes") or () if isinstance(n, str) and n not in watch["notes"]]
        costs.sample()
        if rc is not None:
            return None
        stop = None
        if clock.over_problem():
            stop = ("problem", f"Problem {problem}'s grading was stopped at its time limit ({clock.limit:.0f} s)")
        elif watch["current"] is not None and clock.over(test_wall0, test_cpu0, opts.per_test):
            stop = ("test", f"this test did not finish in {opts.per_test:.0f} s and was stopped "
                    "(an endless loop, or far too slow)")
        if stop:
            _kill_group(proc)
            proc.wait()
            return stop
        time.sleep(0.2)


class Costs:
    """Where a problem's grading time goes, for the cost table (dev/bench/bench_phases.py): wall
    and CPU seconds of each phase (start-up to the first test, each test, between and after
    tests), the CPU of every process of the grading (the test process, its workers, the scripts
    it runs) and of the test process alone (the trusted side). Sampled at each look of the
    watchdog (a /proc scan, about 1 ms): a process that lives less than one look is missed."""

    def __init__(self, tag: str):
        self.tree, self.spent, self.phase, self.pid, self.last = limits.TaggedCPU(tag), {}, "start-up", None, None

    def begin(self, pid: int) -> None:
        self.pid, self.phase, self.last = pid, "start-up", None
        self.sample()

    def now_in(self, phase: str) -> None:
        self.sample()
        self.phase = phase

    def sample(self) -> None:
        now = (time.monotonic(), self.tree.total(), limits.cpu_seconds(self.pid))
        if self.last is not None:
            row = self.spent.setdefault(self.phase, {"wall": 0.0, "cpu": 0.0, "trusted_cpu": 0.0})
            for key, a, b in zip(("wall", "cpu", "trusted_cpu"), now, self.last):
                # an ended test process reads None: keep what it had
                row[key] = round(row[key] + max(0.0, a - b), 3) if a is not None and b is not None else row[key]
        if all(v is not None for v in now):
            self.last = now


class _ProblemClock:
    """Time charged to one problem's grading and to its current test: CPU time of the grading
    process and its workers, by limits.exceeded's rule; the whole grading's deadline is a hard
    wall limit."""

    def __init__(self, tag: str, limit: float, hard_deadline: float):
        self.tree, self.limit, self.hard = limits.TaggedCPU(tag), limit, hard_deadline
        self.wall0, self.cpu0 = time.monotonic(), self.tree.total()
        self._cpu, self._at = self.cpu0, 0.0

    def cpu(self) -> float | None:
        if time.monotonic() - self._at >= 2.0:  # a /proc scan every 2 s is plenty
            self._cpu, self._at = self.tree.total(), time.monotonic()
        return self._cpu

    def over(self, wall0: float, cpu0: float | None, limit: float) -> bool:
        def used():
            now = self.cpu()
            return None if now is None or cpu0 is None else now - cpu0
        return limits.exceeded(time.monotonic() - wall0, used, limit)

    def over_problem(self) -> bool:
        return time.monotonic() >= self.hard or self.over(self.wall0, self.cpu0, self.limit)

    def left(self) -> float:
        """Seconds the problem may still run, as far as the hard limits go."""
        return max(0.0, min(self.hard, self.wall0 + limits.WALL_FACTOR * self.limit) - time.monotonic())


def run_problem(problem: int, kit: Path, work: Path, tests: list[dict], opts, deadline: float,
                user=None, sweep=None) -> dict:
    """Run one problem's graded tests in a child process (restarted after a kill). opts: a
    grading.Options; user: the student user the workers run as (None: this user); sweep: the
    folders that user may write in, cleared after each run."""
    pending = [t["nodeid"] for t in tests]
    done: dict[str, dict] = {}
    started = time.monotonic()
    status, attempts, outputs, memory, notes = "graded", 0, [], {}, []
    # Worker folders live outside the (root-only) work folder, so the worker user can reach them.
    sandbox_base = Path(tempfile.mkdtemp(prefix=f"grade-sandbox-p{problem}-"))
    tag = sandbox_base.name.rsplit("-", 1)[-1] + os.urandom(4).hex()
    userfiles.own_group(sandbox_base, user)  # passable by this grading's student user only
    # The test process's temporary folder (pytest's tmp_path: a script's kit copy) lies outside
    # the work folder, so that lending its parents to a script's user never opens the work folder.
    scratch = Path(tempfile.mkdtemp(prefix=f"grade-tmp-p{problem}-"))
    clock = _ProblemClock(tag, opts.per_problem, deadline)
    costs = Costs(tag)
    limit = opts.per_problem
    while pending:
        attempts += 1
        run_dir = work / f"p{problem}-run{attempts}"
        run_dir.mkdir()
        home = run_dir / "home"
        home.mkdir()
        events_path, results_path = run_dir / "events.jsonl", run_dir / "results.json"
        args = pending if attempts > 1 or opts.only else [f"tests/problem_{problem}", "-m", SELECT]
        cmd = [sys.executable, "-m", "pytest", *args, "-q", "--color=no", "-p", "grader.events",
               "--continue-on-collection-errors",
               # pytest-timeout's wall limit must not come before the watchdog's, which counts CPU
               f"--timeout={limits.WALL_FACTOR * opts.per_test + 60:.0f}",
               f"--results-json={results_path}"]  # the kit copy's path goes in the environment
        try:
            env = child_env(run_dir, events_path, home)
            # Not on the command line, which every process of the machine may read (/proc/PID/cmdline).
            env["KIT_ROOT_UNDER_TEST"] = str(kit)
            env["KIT_SANDBOX_DENY"] = os.pathsep.join([str(work), str(scratch)])  # nor may the workers read these
            env["TMPDIR"] = str(scratch)
            env["KIT_SANDBOX_ROOT"] = str(sandbox_base)
            env["KIT_SANDBOX_TAG"] = tag
            # The grading's limits, for the test process (below) and every worker it starts.
            env["KIT_SANDBOX_MEMORY_GB"] = str(opts.memory_gb)
            env["KIT_SANDBOX_FILE_SIZE_MB"] = str(opts.file_size_mb)
            env["KIT_SANDBOX_PROCESSES"] = str(opts.processes)
            if opts.per_part:
                env["KIT_TIME_LIMIT_DEFAULT"] = str(opts.per_part)
            if user is not None:
                env["KIT_SANDBOX_USER"] = user.pw_name
                env["KIT_SANDBOX_LOCKED"] = "1"              # grade() holds the user's lock
                if sweep:
                    env["KIT_SANDBOX_SWEEP"] = json.dumps(sweep)
                if os.environ.get("KIT_SANDBOX_SWEEP_KEEP"):
                    env["KIT_SANDBOX_SWEEP_KEEP"] = os.environ["KIT_SANDBOX_SWEEP_KEEP"]
            else:  # the workers run as the user this command said (none: not a default's)
                env["KIT_SANDBOX_USER"] = "-no-student-user-"
            # The pytest process is trusted (it runs no student code): it keeps this user; the
            # workers it starts switch to the unprivileged one.
            proc = subprocess.Popen(cmd, cwd=REPO_ROOT, env=env,
                                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, start_new_session=True,
                                    preexec_fn=limits.preexec(clock.left() * (os.cpu_count() or 1) + 60, None,
                                                              opts.memory_gb, opts.file_size_mb))
        except OSError as exc:               # the grader's machine, not the submission
            status, reason = "crashed", f"Problem {problem}'s tests could not be started ({exc})"
            break
        output = CappedReader(proc.stdout, opts.output_kb * 1024, opts.output_kb * 1024)
        watch = {"reports": {}, "current": None, "finished": False, "memory": {}, "notes": notes,
                 "costs": costs}
        try:
            stop = _watch(proc, events_path, watch, clock, opts, problem)
        except BaseException:                  # Ctrl+C, SIGTERM: never leave the child running
            _kill_group(proc)
            raise
        reports, current, finished = watch["reports"], watch["current"], watch["finished"]
        memory = watch["memory"] or memory
        _kill_group(proc)                      # children it left behind in its group
        if user is not None:                   # every process of the user, every file it left
            accounts.kill_user(user.pw_uid)
            userfiles.remove_user_files(user.pw_uid, sweep)
        outputs.append(output.text())
        harness = _harness_results(results_path) if finished and stop is None else {}
        forged = [n for n, r in harness.items() if n in reports
                  and (r.get("outcome") or "failed") != _combine(reports[n])[0]]
        if forged:
            # The harness's file disagrees with what pytest reported test by test: the code
            # under test rewrote it (an atexit handler, say). Nothing of this run counts.
            for nodeid in pending:
                done[nodeid] = {"outcome": "failed", "message":
                                f"Problem {problem}: the results of this run were changed by the code "
                                "under test (they disagree with pytest's own reports); its tests score zero."}
            status, reason, pending = "results tampered with", "", []
            outputs.append(f"tampered results for: {forged[:5]}")
            break
        for nodeid in list(pending):
            if nodeid in harness:
                r = harness[nodeid]
                done[nodeid] = {"outcome": r.get("outcome") or r.get("status") or "failed",
                                "message": r.get("message") or r.get("output") or "",
                                "sentence": r.get("sentence"), "grader_error": r.get("grader_error") is True}
            elif nodeid in reports and any(r["when"] == "teardown" for r in reports[nodeid]):
                outcome, message = _combine(reports[nodeid])
                done[nodeid] = {"outcome": outcome, "message": message}
        culprit = current if current in pending and current not in done else None
        if culprit:
            why = stop[1] if stop else limits.describe_exit(proc.returncode, "the grading process")
            done[culprit] = {"outcome": "failed", "message": f"Problem {problem}: {why}."}
        progress = [n for n in pending if n in done]
        pending = [n for n in pending if n not in done]
        if stop and stop[0] == "problem":
            status = "time limit"
            reason = stop[1] + ": this test did not run."
            break
        if pending and (not progress or attempts >= MAX_ATTEMPTS):
            status = "crashed"
            reason = (f"Problem {problem}'s grading process stopped (exit status {proc.returncode}) "
                      "before this test ran.")
            break
        if pending and clock.over_problem():
            status, reason = "time limit", f"Problem {problem}'s time limit ({limit:.0f} s) was reached before this test ran."
            break
        if culprit and status == "graded":
            status = "graded after a restart"
    else:
        reason = ""
    for nodeid in pending:
        done[nodeid] = {"outcome": "failed", "message": reason}
    shutil.rmtree(sandbox_base, ignore_errors=True)
    shutil.rmtree(scratch, ignore_errors=True)
    return {"status": status, "seconds": round(time.monotonic() - started, 1), "attempts": attempts,
            "memory_mib": memory, "output_tail": "\n".join(outputs)[-20000:], "results": done,
            "notes": notes, "costs": costs.spent}
