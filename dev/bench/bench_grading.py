"""Benchmark: the cost of grading through grader/commands/grade.py, and of a whole class with grade_all.py.

    python dev/bench/bench_grading.py [--problems 1] [--rounds 2] [--class-size 4] [--jobs 2]

1. One submission (the reference, in the kit's layout), interleaved rounds of:
   baseline   python -m pytest tests/problem_N -m "part or e2e" --kit-root=SUB --results-json=F
              (the same graded tests in one plain pytest process per problem)
   grade.py   python -m grader grade SUB --problems N (discovery, one test process with
              limits for the problems graded, the per-test watchdog, merged results)
   and, with --full, the plain `pytest tests/problem_N --kit-root=SUB` (every test of the
   folder, the grader command before grade.py); with --before DIR, DIR/grader/commands/grade.py of a
   checkout of an earlier version of the kit (`git worktree add DIR REV`),
   the cost of isolation being the ratio of grade.py to it (goal: at most 1.30).
   Prints the median wall and CPU time of each and the ratios to the baseline (goal: at most
   1.30). CPU time (user + sys of the command and its children) is far less sensitive to
   the machine's load than wall time.
2. A class of --class-size submissions (reference, starter and a mutant, in turn) graded by
   grade_all.py --jobs J; prints the wall time, the time per submission and the time for 40
   submissions extrapolated linearly from it (the pool is kept full; say so when reporting).

Absolute seconds depend on the machine's load: compare the ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
from grader.commands import make_starter  # noqa: E402
from grader.layout import GRADED, SELECT  # noqa: E402
from grader.setup_checks import SetupError, check_setup  # noqa: E402
from grader.testlist import build_manifest  # noqa: E402

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")


def reference_submission(dst: Path, problems) -> Path:
    for p in problems:
        (dst / f"Problem_{p}").mkdir(parents=True, exist_ok=True)
        for name in GRADED[p]:
            shutil.copy2(REPO / f"Problem_{p}" / f"{name}.py", dst / f"Problem_{p}" / f"{name}.py")
    return dst


def _starter_submission(dst: Path, problems) -> Path:
    for p in problems:
        (dst / f"Problem_{p}").mkdir(parents=True, exist_ok=True)
        for name in GRADED[p]:
            text = (REPO / f"Problem_{p}" / f"{name}.py").read_text(encoding="utf-8")
            (dst / f"Problem_{p}" / f"{name}.py").write_text(
                make_starter.strip_source(text, f"Problem_{p}/{name}.py")[0], encoding="utf-8")
    return dst


def _mutant_submission(dst: Path, problems) -> Path:
    """The reference with circle_phi (1.vi) returning its input: one mistake."""
    reference_submission(dst, problems)
    if 1 in problems:
        path = dst / "Problem_1" / "svm_tf.py"
        text = path.read_text(encoding="utf-8")
        region = next(r for r in make_starter.find_regions(text) if r.where == "circle_phi")
        lines = text.splitlines(keepends=True)
        body = [region.indent + "phi = np.asarray(x, dtype=np.float32)\n"]
        path.write_text("".join(lines[:region.start + 1] + body + lines[region.end:]), encoding="utf-8")
    return dst


CPU = []   # CPU seconds (user + sys, the command and every process it waited for) per _timed call


def _timed(cmd, cwd=REPO) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    took = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    if proc.returncode not in (0, 1):   # pytest: 1 = some test failed; both still graded
        sys.exit(f"failed ({proc.returncode}): {' '.join(map(str, cmd))}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return took


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", default="1")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--class-size", type=int, default=4)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--full", action="store_true", help="also time plain `pytest tests/problem_N`")
    parser.add_argument("--before", default=None,
                        help="a checkout of the kit before worker isolation: also time its grade.py")
    args = parser.parse_args(argv)
    problems = sorted(int(p) for p in args.problems.split(","))
    try:
        check_setup(problems)
        build_manifest()              # collected once and cached, as grade_all.py does
    except SetupError as exc:
        sys.exit(str(exc))
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench-grading-") as tmp:
        tmp = Path(tmp)
        sub = reference_submission(tmp / "ref", problems)
        # the baseline runs the problems one after the other in one process each, like grade.py
        plain = [[py, "-m", "pytest", f"tests/problem_{p}", "-q", "-m", SELECT, f"--kit-root={sub}",
                  f"--results-json={tmp / f'base{p}.json'}"] for p in problems]
        full = [[py, "-m", "pytest", f"tests/problem_{p}", "-q", f"--kit-root={sub}"] for p in problems]
        via = [py, str(REPO / "grader" / "commands" / "grade.py"), str(sub), "--problems", args.problems,
               "--out", str(tmp / "graded.json"), "--quiet"]
        before = None
        if args.before:
            before_root = Path(args.before).resolve()  # an older checkout: its grading command where it was
            before_cmd = next((c for c in (before_root / "grader" / "commands" / "grade.py",
                                           before_root / "tools" / "grade.py") if c.is_file()), None)
            before = [py, str(before_cmd), str(sub), "--problems",
                      args.problems, "--out", str(tmp / "before.json"), "--quiet"]
        times = {"baseline": [], "grade.py": [], "full": [], "before": []}
        cpu = {"baseline": [], "grade.py": [], "full": [], "before": []}
        for r in range(args.rounds):
            order = ["baseline", "grade.py"] if r % 2 == 0 else ["grade.py", "baseline"]
            if before:
                order.insert(r % 2, "before")
            if args.full:
                order.append("full")
            for what in order:
                n = len(CPU)
                if what == "baseline":
                    times[what].append(sum(_timed(c) for c in plain))
                elif what == "full":
                    times[what].append(sum(_timed(c) for c in full))
                elif what == "before":
                    times[what].append(_timed(before, cwd=Path(args.before)))
                else:
                    times[what].append(_timed(via))
                cpu[what].append(sum(CPU[n:]))
                print(f"round {r + 1}: {what} {times[what][-1]:.1f} s wall, {cpu[what][-1]:.1f} s CPU",
                      file=sys.stderr)
        graded = json.loads((tmp / "graded.json").read_text())
        assert graded["score"] == graded["max_score"], f"the reference must get full marks: {graded['parts']}"

        if args.class_size < 1:
            class_s = None
        klass = tmp / "class"
        makers = [reference_submission, _starter_submission, _mutant_submission]
        for i in range(args.class_size):
            makers[i % 3](klass / f"student_{i:02d}", problems)
        if args.class_size > 0:
            out = tmp / "class_out"
            t0 = time.perf_counter()
            proc = subprocess.run([py, str(REPO / "grader" / "commands" / "grade_all.py"), str(klass), "--out-dir", str(out),
                                   "--jobs", str(args.jobs), "--problems", args.problems],
                                  capture_output=True, text=True)
            class_s = time.perf_counter() - t0
            if proc.returncode != 0:
                sys.exit(f"grade_all.py failed:\n{proc.stderr[-3000:]}")

    med = {k: statistics.median(v) for k, v in times.items() if v}
    mcpu = {k: statistics.median(v) for k, v in cpu.items() if v}
    print(f"\nGrading one submission (reference), Problem(s) {args.problems}, median of {args.rounds} "
          f"interleaved rounds; machine load inflates absolute seconds, compare ratios.\n")
    print("| how | wall (s) | wall ratio | CPU (s) | CPU ratio |")
    print("| --- | ---: | ---: | ---: | ---: |")
    rows = [("baseline", f"baseline: `pytest tests/problem_N -m \"{SELECT}\"`"),
            ("before", "`the grading command of the --before checkout"),
            ("grade.py", "`grader/commands/grade.py` (limits, watchdog, merged results)"),
            ("full", "plain `pytest tests/problem_N` (every test of the folder)")]
    for key, label in rows:
        if key in med:
            print(f"| {label} | {med[key]:.1f} | {med[key] / med['baseline']:.2f} | {mcpu[key]:.1f} | "
                  f"{mcpu[key] / mcpu['baseline']:.2f} |")
    if "before" in med:
        print(f"\nCost of isolation (grade.py now / before): wall {med['grade.py'] / med['before']:.2f}, "
              f"CPU {mcpu['grade.py'] / mcpu['before']:.2f} (goal: at most 1.30)")
    if class_s is None:
        return 0
    per = class_s / args.class_size
    print(f"\n| class | submissions | --jobs | wall (s) | per submission (s) | 40 submissions, extrapolated (min) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    print(f"| grade_all.py, Problem(s) {args.problems} | {args.class_size} | {args.jobs} | {class_s:.0f} | "
          f"{per:.1f} | {40 * per / 60:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
