"""Grading one submission: intake, the student user, each problem's run, the merged results."""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, fields
from pathlib import Path

from grader import layout, results as results_doc, tripwire
from grader.layout import REPO_ROOT
from grader.results import merge, problem_of as _problem_of
from grader.sandbox import accounts, limits, shield, userfiles
from grader.intake import SubmissionError, discover
from grader.runner import run_problems
from grader.setup_checks import SetupError, check_setup, check_user, student_user
from grader.testlist import build_manifest


@dataclass
class Options:
    """How one grading runs; the defaults are the limits docs/grading.md documents. Time limits
    count CPU time with a wall cap (limits.exceeded); `total` is wall time."""
    per_test: float = 240.0        # seconds a test may run (the watchdog)
    per_part: float | None = None  # worker seconds for all of a part's calls (None: points.toml)
    per_problem: float = 600.0     # seconds for one problem's tests
    total: float = 1500.0          # wall seconds for the whole grading
    memory_gb: float = limits.MEMORY_GB       # address space of a test process and of each worker
    file_size_mb: float = limits.FILE_SIZE_MB
    processes: int = limits.PROCESSES         # of the student user (RLIMIT_NPROC; root only)
    output_kb: int = 256           # printed output of a test process kept (head and tail)
    run_as: str | None = None      # the student user (None: grader-student)
    keep: bool = False             # keep the work folder
    only: str | None = None        # a pytest -k subset (the kit's own fast tests)

    @classmethod
    def of(cls, namespace) -> "Options":
        """The options in an argparse namespace (or any object) that has some of these names."""
        return cls(**{f.name: getattr(namespace, f.name) for f in fields(cls) if hasattr(namespace, f.name)})


def _scrub(text: str, work: Path | None) -> str:
    """Grader paths never reach the results: the repository and the work folder are renamed."""
    text = text.replace(str(REPO_ROOT), "<kit>")
    if work is not None:
        text = text.replace(str(work / "kit"), "<submission>").replace(str(work), "<grading>")
    return text


def grade(submission, problems=(1, 2, 3), opts=None, manifest=None, work_root=None) -> dict:
    """Grade one submission; returns the results document (never raises for a bad submission)."""
    opts = opts if isinstance(opts, Options) else Options.of(opts) if opts is not None else Options()
    t0 = time.monotonic()
    deadline = t0 + opts.total
    results = results_doc.empty(str(submission))
    try:
        check_setup(problems)
        manifest = manifest or build_manifest(opts.only)
    except SetupError as exc:
        results["setup_error"] = str(exc)
        results["execution_time"] = round(time.monotonic() - t0, 1)
        return results
    results["manifest_digest"] = manifest["digest"]
    tests = [t for t in manifest["tests"] if _problem_of(t) in problems]
    try:
        user, warning = student_user(opts.run_as)
    except SetupError as exc:
        results["setup_error"] = str(exc)
        results["execution_time"] = round(time.monotonic() - t0, 1)
        return results
    if sys.platform != "linux":
        warning = "; ".join(filter(None, [warning, f"grading on {sys.platform} is untested (supported: Linux); "
                                                   "time limits count wall time there (no /proc)"]))
    if warning:
        results["warnings"].append(warning)
        print(f"grader: warning: {warning}", file=sys.stderr)
    if user is not None:
        # One grading per student user at a time, from here on (the check below runs as the user:
        # another grading's clean-up, which kills every process of the user, must not hit it).
        accounts.user_lock(user)
        problem = check_user(user)
        if problem:
            accounts.user_unlock(user)
            results["setup_error"] = problem
            results["execution_time"] = round(time.monotonic() - t0, 1)
            return results
    sweep = None
    if user is not None:
        # One grading per student user at a time (its processes and files are removed between
        # workers); the repository hardened while grading (undone at the end); the folders the
        # user may write in, found once for this grading.
        shield.harden_repository()
        sweep = userfiles.writable_places(user, userfiles.sweep_skip())
        accounts.kill_user(user.pw_uid)
        userfiles.remove_user_files(user.pw_uid, sweep)
    work = Path(tempfile.mkdtemp(prefix="grade-", dir=work_root))
    # From here on the submission's files and their copy in `work` are data to this process.
    tripwire.forbid(Path(submission).resolve(), work, allow=layout.own_code())
    try:
        os.chmod(work, 0o700)  # the submission's copy and the results: for the trusted side only
        runs = {}
        try:
            kit, notes = discover(Path(submission), work, problems)
            results["notes"] = notes
        except SubmissionError as exc:
            results["notes"] = [f"the submission could not be read: {exc}; every part gets zero"]
            kit = None
        if kit is None:
            for problem in problems:
                runs[problem] = {"status": "not graded", "results": {
                    t["nodeid"]: {"outcome": "failed", "message": results["notes"][0]}
                    for t in tests if _problem_of(t) == problem}}
        else:
            runs = run_problems(problems, kit, work, tests, opts, deadline, user, sweep)
        for problem in problems:
            results["problems"][str(problem)] = {
                k: (_scrub(v, work) if isinstance(v, str) else v)
                for k, v in runs[problem].items() if k not in ("results", "notes")}
            results["notes"] += [_scrub(n, work) for n in runs[problem].get("notes", ())]
        results.update(merge(tests, runs, lambda text: _scrub(text, work)))
        results["complete"] = True
    finally:
        if user is not None:  # nothing of the student user outlives the grading
            accounts.kill_user(user.pw_uid)
            userfiles.remove_user_files(user.pw_uid, sweep)
        if not opts.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            results["work_dir"] = str(work)
        shield.restore_repository()
        accounts.user_unlock(user)
    results["execution_time"] = round(time.monotonic() - t0, 1)
    return results_doc.sanitize(results)


def print_table(results: dict, out=sys.stdout) -> None:
    if results.get("setup_error"):
        print(f"SETUP ERROR: {results['setup_error']}", file=out)
        return
    for note in results["notes"]:
        print(f"note: {note}", file=out)
    for n, p in results["problems"].items():
        print(f"Problem {n}: {p.get('status')} in {p.get('seconds', 0)} s"
              + (f" ({p['attempts']} runs)" if p.get("attempts", 1) > 1 else ""), file=out)
    print(f"{'part':<8}{'tests passed':>14}{'points':>12}", file=out)
    for label, row in results["parts"].items():
        print(f"{label:<8}{str(row['passed']) + '/' + str(row['tests']):>14}"
              f"{row['score']:>7g}/{row['max_score']:<4g}", file=out)
    for label, row in results["e2e"].items():
        print(f"{label + '*':<8}{str(row['passed']) + '/' + str(row['tests']):>14}"
              f"{row['score']:>7g}/{row['max_score']:<4g}", file=out)
    print(f"{'total':<22}{results['score']:>7g}/{results['max_score']:<4g}"
          + ("   (* end-to-end check)" if results["e2e"] else ""), file=out)
