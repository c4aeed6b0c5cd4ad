"""The graded tests of a grading in one child pytest process: its environment and limits, the
watchdog that follows its events and stops it at a time limit (per test, per problem, for the
whole grading), and the restart without the test that killed it."""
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
from grader import tripwire
from grader.sandbox import accounts, limits, userfiles
from grader.layout import SELECT


MAX_ATTEMPTS = 4                 # runs per problem graded (1 + restarts after a kill)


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


def start_test_process(cmd: list[str], env: dict, sandbox_base, tag: str, user, preexec=None):
    """Start the test process `cmd` (python -m pytest ...). Where workers are forked (Linux), one
    interpreter imports the libraries for the test process and its worker zygote both
    (entry.trusted_main): it starts in the zygote's own small environment and folder, forks the
    zygote, and only then reads the test process's environment and arguments from a pipe.
    `env` must hold KIT_SANDBOX_TAG=tag (the zygote's and the test process's one tag)."""
    from grader.sandbox import processes
    kw = dict(stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
              start_new_session=True, preexec_fn=preexec)
    if processes.MODE != "fork":
        return subprocess.Popen(cmd, cwd=REPO_ROOT, env=env, **kw)
    made = processes.make_root(sandbox_base, user)
    folder = made / f"zygote-{os.urandom(8).hex()}"
    folder.mkdir(mode=0o700)
    zygote_env = {**limits.env(folder), "KIT_SANDBOX_TAG": tag}
    assert cmd[1] == "-m"
    setup = {"env": {**env, "KIT_SANDBOX_MADE": str(made)}, "cwd": str(REPO_ROOT),
             "module": cmd[2], "args": cmd[3:]}
    r, w = os.pipe()
    try:
        proc = subprocess.Popen(processes.runtime_command("--trusted", str(r), at=made),
                                cwd=folder, env=zygote_env, pass_fds=(r,), **kw)
    finally:
        os.close(r)
    with os.fdopen(w, "wb") as f:
        f.write(json.dumps(setup).encode())
    return proc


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


def _watch(proc, events_path: Path, watch: dict, clocks: "_Clocks", opts) -> tuple | None:
    """Follow the child's events until it ends or a time limit passes (then kill it).

    Returns None when the child ended by itself, else (kind, reason, problem) with kind "test"
    (one test ran past the per-test limit), "problem" (the current problem's limit) or "total"
    (the whole grading's). Limits follow limits.exceeded: CPU time, with a wall cap.
    """
    offset, test_wall0, test_cpu0 = 0, None, None
    costs = watch["costs"]
    costs.begin(proc.pid, clocks.current)
    while True:
        rc = proc.poll()
        new, offset = read_events(events_path, offset)
        for e in new:
            if e["event"] == "start":
                watch["current"] = e["nodeid"]
                costs.now_in(e["nodeid"], clocks.enter(e["nodeid"]))
                test_wall0, test_cpu0 = time.monotonic(), costs.cpu
            elif e["event"] == "report":
                watch["reports"].setdefault(e["nodeid"], []).append(e)
                if e["when"] == "teardown":
                    watch["current"] = None
                    costs.now_in("between and after tests", clocks.current)
            elif e["event"] == "finished":
                watch["finished"], watch["memory"] = True, e.get("memory_mib", {})
                watch["notes"] += [n for n in e.get("notes") or () if isinstance(n, str) and n not in watch["notes"]]
        if new or rc is not None or time.monotonic() - costs.at >= 1.0:  # a /proc scan a second,
            costs.sample()                                                 # and at each event
        if rc is not None:
            return None
        problem, stop = clocks.current, None
        if time.monotonic() >= clocks.hard:
            stop = ("total", f"the whole grading's time limit ({opts.total:.0f} s) was reached", problem)
        elif clocks.over_problem(costs.cpu):
            stop = ("problem", f"Problem {problem}'s grading was stopped at its time limit "
                    f"({opts.per_problem:.0f} s)", problem)
        elif watch["current"] is not None and limits.exceeded(
                time.monotonic() - test_wall0, lambda: _used(costs.cpu, test_cpu0), opts.per_test):
            stop = ("test", f"this test did not finish in {opts.per_test:.0f} s and was stopped "
                    "(an endless loop, or far too slow)", problem)
        if stop:
            _kill_group(proc)
            proc.wait()
            return stop
        time.sleep(0.2)


def _used(now, then):
    return None if now is None or then is None else now - then


class Costs:
    """Where the grading time goes, for the cost table (dev/bench/bench_phases.py): wall and CPU
    seconds of each problem's phases (start-up to the first test, each test, between and after
    tests), the CPU of every process of the grading (the test process, its workers, the scripts
    it runs) and of the test process alone (the trusted side). Sampled at each look of the
    watchdog's events and once a second between them (a /proc scan, a few ms): a process that
    starts and ends between two samples is missed.
    `cpu` is the latest sample of the whole tree: the time limits read it too."""

    def __init__(self, tag: str):
        self.tree, self.spent, self.pid, self.last = limits.TaggedCPU(tag), {}, None, None
        self.phase, self.problem = "start-up", 0
        self.cpu, self.at = self.tree.total(), time.monotonic()

    def begin(self, pid: int, problem: int) -> None:
        self.pid, self.phase, self.problem, self.last = pid, "start-up", problem, None
        self.sample()

    def now_in(self, phase: str, problem: int) -> None:
        self.sample()
        self.phase, self.problem = phase, problem

    def sample(self) -> None:
        self.cpu, self.at = self.tree.total(), time.monotonic()
        now = (self.at, self.cpu, limits.cpu_seconds(self.pid))
        if self.last is not None:
            rows = self.spent.setdefault(self.problem, {})
            row = rows.setdefault(self.phase, {"wall": 0.0, "cpu": 0.0, "trusted_cpu": 0.0})
            for key, a, b in zip(("wall", "cpu", "trusted_cpu"), now, self.last):
                # an ended test process reads None: keep what it had
                row[key] = round(row[key] + max(0.0, a - b), 3) if a is not None and b is not None else row[key]
        if all(v is not None for v in now):
            self.last = now


class _Clocks:
    """The time charged to each problem: from its first test on (the first problem from the
    start), the CPU time of the grading process and its workers, by limits.exceeded's rule; the
    whole grading's deadline is a hard wall limit."""

    def __init__(self, problem_of: dict, limit: float, hard_deadline: float):
        self.problem_of, self.limit, self.hard = problem_of, limit, hard_deadline
        self.started: dict[int, tuple[float, float | None]] = {}
        self.current = 0

    def enter(self, nodeid: str, cpu: float | None = None) -> int:
        """The problem of `nodeid` is now the one running (its clock starts on its first entry)."""
        self.current = self.problem_of.get(nodeid, self.current)
        if self.current not in self.started:
            self.started[self.current] = (time.monotonic(), cpu)
        return self.current

    def over_problem(self, cpu: float | None) -> bool:
        wall0, cpu0 = self.started.get(self.current, (time.monotonic(), cpu))
        if cpu0 is None:  # the first sample after the clock started
            self.started[self.current] = (wall0, cpu)
            cpu0 = cpu
        return limits.exceeded(time.monotonic() - wall0, lambda: _used(cpu, cpu0), self.limit)

    def left(self) -> float:
        """Seconds the run may still go on, as far as the hard limits go."""
        return max(0.0, self.hard - time.monotonic())


def run_problems(problems, kit: Path, work: Path, tests: list[dict], opts, deadline: float,
                 user=None, sweep=None) -> dict[int, dict]:
    """Run the graded tests of `problems` in one child pytest process (one interpreter start,
    one worker zygote for the whole grading), restarted without a test that a time limit
    stopped. Returns one run record per problem. opts: a grading.Options; user: the student
    user the workers run as (None: this user); sweep: the folders that user may write in,
    cleared after each run."""
    from grader.results import problem_of as _problem_of
    problem_of = {t["nodeid"]: _problem_of(t) for t in tests}
    pending = [t["nodeid"] for t in tests]
    done: dict[str, dict] = {}
    state = {p: {"status": "graded", "attempts": 0} for p in problems}
    outputs, memory, notes = [], {}, []
    # Worker folders live outside the (root-only) work folder, so the worker user can reach them.
    sandbox_base = Path(tempfile.mkdtemp(prefix="grade-sandbox-"))
    tag = sandbox_base.name.rsplit("-", 1)[-1] + os.urandom(4).hex()
    userfiles.own_group(sandbox_base, user)  # passable by this grading's student user only
    # The test process's temporary folder (pytest's tmp_path: a script's kit copy) lies outside
    # the work folder, so that lending its parents to a script's user never opens the work folder.
    scratch = Path(tempfile.mkdtemp(prefix="grade-tmp-"))
    clocks = _Clocks(problem_of, opts.per_problem, deadline)
    costs = Costs(tag)
    attempts, max_attempts = 0, 1 + (MAX_ATTEMPTS - 1) * max(1, len(problems))

    def fail(nodeids, message):
        for nodeid in nodeids:
            done.setdefault(nodeid, {"outcome": "failed", "message": message})

    while pending:
        attempts += 1
        for p in {problem_of[n] for n in pending}:
            state[p]["attempts"] += 1
        clocks.enter(pending[0], costs.cpu)
        run_dir = work / f"run{attempts}"
        run_dir.mkdir()
        home = run_dir / "home"
        home.mkdir()
        events_path, results_path = run_dir / "events.jsonl", run_dir / "results.json"
        args = pending if attempts > 1 or opts.only else [
            *(f"tests/problem_{p}" for p in problems), "-m", SELECT]
        cmd = [sys.executable, "-m", "pytest", *args, "-q", "--color=no", "-p", "grader.events",
               # its garbage collections at the end take seconds of a large heap, for warnings
               # that grading does not read
               "-p", "no:unraisableexception", "--continue-on-collection-errors",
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
            # The test process's tripwire (grader/tripwire.py): nothing under these runs there.
            env["KIT_TRIPWIRE"] = json.dumps([str(kit), str(work), str(sandbox_base)])
            env["KIT_TRIPWIRE_REPORT"] = str(run_dir / "tripwire.txt")
            env["KIT_SANDBOX_TAG"] = tag
            # The grading's limits, for the test process (below) and every worker it starts.
            env["KIT_SANDBOX_MEMORY_GB"] = str(opts.memory_gb)
            env["KIT_SANDBOX_FILE_SIZE_MB"] = str(opts.file_size_mb)
            env["KIT_SANDBOX_PROCESSES"] = str(opts.processes)
            for name in ("KIT_SANDBOX_DISK_MB", "KIT_SANDBOX_DISK_FILES"):  # a person's, passed on
                if os.environ.get(name):
                    env[name] = os.environ[name]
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
            proc = start_test_process(cmd, env, sandbox_base, tag, user,
                          limits.preexec(clocks.left() * (os.cpu_count() or 1) + 60, None,
                                         opts.memory_gb, opts.file_size_mb))
        except OSError as exc:               # the grader's machine, not the submission
            for p in state:
                state[p]["status"] = "crashed"
            fail(pending, f"the grading's tests could not be started ({exc})")
            break
        output = CappedReader(proc.stdout, opts.output_kb * 1024, opts.output_kb * 1024)
        watch = {"reports": {}, "current": None, "finished": False, "memory": {}, "notes": notes,
                 "costs": costs}
        try:
            stop = _watch(proc, events_path, watch, clocks, opts)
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
            fail(pending, "the results of this run were changed by the code under test (they "
                          "disagree with pytest's own reports); its tests score zero.")
            for p in {problem_of[n] for n in pending}:
                state[p]["status"] = "results tampered with"
            outputs.append(f"tampered results for: {forged[:5]}")
            pending = []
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
        tripped = run_dir / "tripwire.txt"
        if proc.returncode == tripwire.EXIT_CODE and tripped.is_file():
            # The grader's own fault (stopped before the code ran): the tests not finished fail as
            # the grader's error, and nothing is run again.
            why = tripped.read_text(encoding="utf-8", errors="replace")[:1000]
            for nodeid in pending:
                done.setdefault(nodeid, {"outcome": "failed", "message": why, "grader_error": True})
            for p in {problem_of[n] for n in pending}:
                state[p]["status"] = "grader error"
            notes.append(why)
            pending = []
            break
        culprit = current if current in pending and current not in done else None
        if culprit:
            why = stop[1] if stop else limits.describe_exit(proc.returncode, "the grading process")
            done[culprit] = {"outcome": "failed", "message": f"Problem {problem_of[culprit]}: {why}."}
        progress = [n for n in pending if n in done]
        pending = [n for n in pending if n not in done]
        if stop and stop[0] == "total":
            fail(pending, stop[1] + ": this test did not run.")
            for p in {problem_of[n] for n in pending} | {stop[2]}:
                state[p]["status"] = "time limit"
            pending = []
            break
        if stop and stop[0] == "problem":  # that problem's other tests fail; the others go on
            state[stop[2]]["status"] = "time limit"
            fail([n for n in pending if problem_of[n] == stop[2]], stop[1] + ": this test did not run.")
            pending = [n for n in pending if problem_of[n] != stop[2]]
            continue
        if pending and (not progress or attempts >= max_attempts):
            for p in {problem_of[n] for n in pending}:
                state[p]["status"] = "crashed"
                fail([n for n in pending if problem_of[n] == p],
                     f"Problem {p}'s grading process stopped (exit status {proc.returncode}) "
                     "before this test ran.")
            pending = []
            break
        if culprit and state[problem_of[culprit]]["status"] == "graded":
            state[problem_of[culprit]]["status"] = "graded after a restart"
    shutil.rmtree(sandbox_base, ignore_errors=True)
    shutil.rmtree(scratch, ignore_errors=True)
    runs = {}
    tail = "\n".join(outputs)[-20000:]
    for i, p in enumerate(problems):
        spent = costs.spent.get(p, {})
        runs[p] = {"status": state[p]["status"], "attempts": state[p]["attempts"],
                   "seconds": round(sum(row["wall"] for row in spent.values()), 1),
                   "memory_mib": memory, "output_tail": tail,
                   "results": {n: r for n, r in done.items() if problem_of.get(n) == p},
                   "notes": notes if i == 0 else [], "costs": spent}
    return runs
