"""Grade one submission: the one grading command for graders.

    python -m grader grade SUBMISSION [-o results.json] [-p 1,2,3]
                          [--time-limit-per-problem S] [--total-time-limit S]
                          [--gradescope-json FILE]

SUBMISSION is a folder or a .zip holding the student's graded files in any of these layouts:
the kit's own (Problem_1/svm_tf.py, ...), loose files (svm_tf.py, A2C.py, ..., placed into
Problem_N/ by name), or either of those nested up to three folders deep (a zip with extra top
folders); Problem folders and file names as students spell them (problem 1/, SVM_tf.py), each
such find named in a note. Only the graded files are taken; the given files always come from
this repository. A graded file that is missing gives zero for its parts, saying so.

Each problem's tests (tests/problem_N, only the tests that carry a part or an end-to-end
check) run in their own pytest process with a wall-time limit per test, per problem and for
the whole grading; a process that is killed or dies gives zero to the test it was running
and the rest of the problem is run again without it.

The pytest process is trusted: it holds the reference solution, the grader-only tests and the
results, and never runs the student's code. That code runs only in worker processes the tests
start (grader/sandbox: one per handout part, fresh, with the submission's regions of that part
and the reference's regions of the other parts only), which return values, never verdicts. When
this command runs as root and the user 'grader-student' exists, the workers run as that user,
which cannot read the repository's reference, tests or tools, or this command's work folder;
everywhere they get limits on memory, CPU time, file size and wall time (a time budget per part),
and an audit-hook guard (no processes, signals, sockets, or files outside their own folder).

A missing data set is an error of the grader's setup: the command stops before grading
(exit status 3, results file with "setup_error"), so the maximum score is the same on
every machine. A pointed test that skips counts as failed, for the same reason.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # run as a file: the grader package is two folders up
    sys.path.insert(0, str(REPO_ROOT))
from grader.grading import Options, grade, print_table  # noqa: E402
from grader.layout import GRADED  # noqa: E402
from grader.results import SCHEMA, problem_of, to_gradescope, write_json  # noqa: E402
from grader.sandbox import limits  # noqa: E402
from grader.sandbox.accounts import STUDENT_USER  # noqa: E402
from grader.setup_checks import SetupError, check_setup, check_user, student_user, warn_of_other_copies  # noqa: E402
from grader.testlist import build_manifest  # noqa: E402

PROG = "python -m grader grade"
# The grading's limits: (option, Options field, type, metavar, help); see docs/grading.md#limits.
LIMIT_OPTIONS = [
    ("--time-limit-per-test", "per_test", float, "S", "seconds a test may run (CPU, wall cap {wall}x; default {default})"),
    ("--time-limit-per-part", "per_part", float, "S", "worker seconds for all of a part's tests (default: tests/points.toml "
     "[time_limits]; this replaces its default, parts with a limit of their own keep it)"),
    ("--time-limit-per-problem", "per_problem", float, "S", "seconds for one problem's tests (CPU, wall cap {wall}x; default {default})"),
    ("--total-time-limit", "total", float, "S", "wall seconds for the whole grading (default {default})"),
    ("--memory-limit-gb", "memory_gb", float, "GB", "address space of each test process and worker (default {default}; "
     "TensorFlow needs about 3)"),
    ("--file-size-limit-mb", "file_size_mb", float, "MB", "largest file a test process or worker may write (default {default})"),
    ("--process-limit", "processes", int, "N", "processes and threads of the student user, as root (default {default})"),
    ("--output-limit-kb", "output_kb", int, "KB", "printed output of a test process kept, head and tail (default {default})"),
]
D = Options()   # the defaults


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("submission", nargs="?", help="the submission: a folder or a .zip")
    parser.add_argument("--check-setup", action="store_true",
                        help="only check that this machine can grade (data sets, test list, student user), then exit")
    parser.add_argument("-o", "--out", default="results.json", metavar="FILE", help="results file (default: results.json)")
    parser.add_argument("--gradescope-json", default=None, metavar="FILE", help="also write Gradescope's results.json here")
    parser.add_argument("-p", "--problems", default="1,2,3", metavar="1,2,3", help="problems to grade, e.g. 1,3 (default 1,2,3)")
    for flag, dest, kind, metavar, text in LIMIT_OPTIONS:
        default = getattr(D, dest)
        parser.add_argument(flag, dest=dest, type=kind, default=default, metavar=metavar,
                            help=text.format(wall=f"{limits.WALL_FACTOR:g}", default=f"{default:g}" if default else "-"))
    parser.add_argument("--run-as", default=None, metavar="USER", help=f"user the student's code runs as when root (default {STUDENT_USER})")
    parser.add_argument("--manifest", default=None, metavar="FILE", help="test list from an earlier collection (grade-all passes it)")
    parser.add_argument("--only", default=None, help=argparse.SUPPRESS)  # -k subset: the kit's own tests
    parser.add_argument("--keep", action="store_true", help="keep the work folder (debugging)")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    args = parser.parse_args(argv)
    if args.submission is None and not args.check_setup:
        parser.error("name the submission to grade (a folder or a .zip), or pass --check-setup")
    try:
        args.problem_list = sorted({int(p) for p in args.problems.split(",") if p.strip()})
    except ValueError:
        parser.error(f"--problems must list problem numbers like 1,2,3, not {args.problems!r}")
    if not args.problem_list or any(p not in GRADED for p in args.problem_list):
        parser.error(f"--problems must name some of 1, 2, 3, not {args.problems!r}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if os.name == "nt":
        print(f"{PROG}: grading runs on Linux or macOS (the student's code runs in worker processes "
              "with POSIX limits); on Windows use WSL or Gradescope", file=sys.stderr)
        return 2
    if args.check_setup:
        try:
            user, _ = student_user(args.run_as)
            problem = user and check_user(user)
            if problem:
                raise SetupError(problem)
            check_setup(GRADED)
            manifest = build_manifest(args.only)
        except SetupError as exc:
            print(f"grader grade: {exc}", file=sys.stderr)
            return 3
        if user is not None:
            warn_of_other_copies(user)
        counts = {p: sum(problem_of(t) == p for t in manifest["tests"]) for p in GRADED}
        print("ready to grade: " + ", ".join(f"Problem {p}: {n} graded tests" for p, n in counts.items())
              + f"; {sum(t['points'] for t in manifest['tests']):g} points")
        return 0
    manifest = json.loads(Path(args.manifest).read_text()) if args.manifest else None
    # SIGTERM (a platform's own time limit) unwinds like Ctrl+C: children are killed, and the
    # results file still says what happened.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(143))
    try:
        results = grade(args.submission, args.problem_list, Options.of(args), manifest)
    except (KeyboardInterrupt, SystemExit, Exception) as exc:
        interrupted = not isinstance(exc, Exception)
        write_json(args.out, {"schema": SCHEMA, "submission": str(args.submission), "complete": False,
                              "setup_error": None if interrupted else f"grader grade failed: {exc!r}",
                              "notes": ["grading was interrupted"] if interrupted else [],
                              "tests": [], "parts": {}, "e2e": {}, "score": 0.0, "max_score": 0.0})
        if interrupted:
            raise
        print(f"grader grade: internal error: {exc!r}", file=sys.stderr)
        results = json.loads(Path(args.out).read_text())
        if args.gradescope_json:
            write_json(args.gradescope_json, to_gradescope(results))
        return 3
    write_json(args.out, results)
    if args.gradescope_json:
        write_json(args.gradescope_json, to_gradescope(results))
    if not args.quiet:
        print_table(results)
        print(f"results written to {args.out}")
    elif results.get("setup_error"):
        print(f"grader grade: {results['setup_error']}", file=sys.stderr)
    return 3 if results.get("setup_error") else 0


if __name__ == "__main__":
    sys.exit(main())
