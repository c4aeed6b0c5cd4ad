"""Benchmark: where the time of grading one submission goes, phase by phase.

    python dev/bench/bench_phases.py [-p 1,2,3] [--rounds 1] [--gradescope] [--helpers N]

Grades the reference (in the kit's layout) with `python -m grader grade` and prints, per problem
and for the whole submission, wall and CPU seconds split by phase: the start-up (the one
pytest process of a grading, its imports and collection, up to its first test; charged to the
first problem), each part's tests,
each end-to-end check, and the ending; CPU both of everything (the test process and its
workers) and of the trusted test process alone (its own reference work: stand-in networks,
HOG, trusted episodes). Beside it, measured in the same run: a bare
`python -c "import tensorflow"`, the yardstick of the table's ratios. With --gradescope, also
a Gradescope run: the autograder zip unpacked as Gradescope lays it out, its run_autograder on
the reference's zip as a submission.

The phase figures come from the grading's own record (results.json, problems.N.costs: the
watchdog samples /proc at each test's start and end); the totals are the command's own
(user + sys of it and every process it waited for). Absolute seconds depend on the machine's
load: say the load when quoting, and compare ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
from grader.layout import datasets_dir, part_key  # noqa: E402
from grader.testlist import build_manifest  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grading import reference_submission  # noqa: E402  (the reference in the kit's layout)


def timed(cmd, cwd=REPO, env=None) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the command and its waited-for descendants, the finished process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, proc


def phase_rows(results: dict) -> list[tuple[str, str, dict]]:
    """(problem, phase, {"wall", "cpu", "trusted_cpu"}) from a results document."""
    label = {}
    for t in results["tests"]:
        label[t["name"]] = f"{t['part']} {'end-to-end check' if t['e2e'] else 'tests'}"
    rows = []
    for problem, info in sorted(results["problems"].items()):
        grouped: dict[str, dict] = defaultdict(lambda: {"wall": 0.0, "cpu": 0.0, "trusted_cpu": 0.0})
        for phase, spent in (info.get("costs") or {}).items():
            name = label.get(phase, phase)
            for key in ("wall", "cpu", "trusted_cpu"):
                grouped[name][key] += spent.get(key) or 0.0
        order = sorted(grouped, key=lambda n: (n != "start-up", n == "between and after tests",
                                               part_key(n.split()[0]) if n[0].isdigit() else (0, 0), n))
        rows += [(problem, name, grouped[name]) for name in order]
    return rows


def gradescope_run(tmp: Path, sub_zip: Path) -> tuple[float, float, dict]:
    """Build the autograder, lay it out as Gradescope does (/autograder/source, submission/,
    results/), run its run_autograder on the submission zip; (wall, CPU, results.json)."""
    zip_path = tmp / "autograder.zip"
    proc = subprocess.run([sys.executable, "-m", "grader", "make-autograder", "-o", str(zip_path), "--no-datasets"],
                          cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"make-autograder failed:\n{proc.stderr[-3000:]}")
    root = tmp / "autograder"
    with zipfile.ZipFile(zip_path) as z:
        z.extractall(root / "source")
    (root / "submission").mkdir()
    with zipfile.ZipFile(sub_zip) as z:
        z.extractall(root / "submission")
    shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), AUTOGRADER_PYTHON=sys.executable,
               KIT_DATASETS=str(datasets_dir()))   # the data beside the kit, not copied into the zip
    wall, cpu, proc = timed(["bash", str(root / "run_autograder")], cwd=root, env=env)
    return wall, cpu, json.loads((root / "results" / "results.json").read_text())


def add_helpers(sub: Path, problems, n: int) -> None:
    """n honest helper modules in each problem's folder, imported (through one more of the
    student's own) by every graded file: a student who splits the work into modules."""
    from grader.layout import GRADED
    table = "TABLE = [\n" + "    1.0,\n" * 30000 + "]\n"
    for p in problems:
        folder = sub / f"Problem_{p}"
        for i in range(n):
            (folder / f"own_part_{i}.py").write_text(table, encoding="utf-8")
        (folder / "own_parts.py").write_text("".join(f"import own_part_{i}  # noqa: F401\n" for i in range(n)),
                                             encoding="utf-8")
        for name in GRADED[p]:
            path = folder / f"{name}.py"
            path.write_text(path.read_text(encoding="utf-8") + "\nimport own_parts  # noqa: E402,F401\n",
                            encoding="utf-8")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python dev/bench/bench_phases.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("-p", "--problems", default="1,2,3")
    parser.add_argument("--rounds", type=int, default=1, help="gradings to time (the table shows the last)")
    parser.add_argument("--gradescope", action="store_true", help="also time a Gradescope run")
    parser.add_argument("--helpers", type=int, default=0, metavar="N",
                        help="the reference with N modules of the student's own (300 KB each) beside each "
                             "graded file, which imports them: what honest helpers cost a grading")
    args = parser.parse_args(argv)
    problems = sorted(int(p) for p in args.problems.split(","))
    # The test list is collected once per version of the tests and cached (as for a class): not timed.
    build_manifest()
    with tempfile.TemporaryDirectory(prefix="bench-phases-") as tmp:
        tmp = Path(tmp)
        sub = reference_submission(tmp / "ref", problems)
        if args.helpers:
            add_helpers(sub, problems, args.helpers)
        imports, gradings = [], []
        for _ in range(args.rounds):
            wall, cpu, _ = timed([sys.executable, "-c", "import tensorflow"],
                                 env=dict(os.environ, TF_CPP_MIN_LOG_LEVEL="3"))
            imports.append((wall, cpu))
            out = tmp / "results.json"
            wall, cpu, proc = timed([sys.executable, "-m", "grader", "grade", str(sub), "-p", args.problems,
                                     "-o", str(out), "-q"])
            if proc.returncode != 0:
                sys.exit(f"grading failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
            gradings.append((wall, cpu))
        results = json.loads(out.read_text())
        scored = f"{results['score']:g}/{results['max_score']:g}"
        gs = None
        if args.gradescope:
            sub_zip = tmp / "submission.zip"
            with zipfile.ZipFile(sub_zip, "w") as z:
                for f in sorted(sub.rglob("*.py")):
                    z.write(f, f.relative_to(sub).as_posix())
            gs = gradescope_run(tmp, sub_zip)
    load = os.getloadavg()[0]
    imp_wall, imp_cpu = min(imports, key=lambda x: x[1])
    g_wall, g_cpu = gradings[-1]
    print(f"\nGrading the reference{f' with {args.helpers} helpers per problem' if args.helpers else ''}, "
          f"Problem(s) {args.problems}: {scored}; {os.cpu_count()} CPUs, "
          f"load {load:.1f} at the end; bare `python -c \"import tensorflow\"`: {imp_wall:.1f} s wall, "
          f"{imp_cpu:.1f} s CPU (the ratios' yardstick).\n")
    print("| problem | phase | wall (s) | CPU, all (s) | CPU, trusted side (s) | CPU / import |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for problem, phase, spent in phase_rows(results):
        print(f"| {problem} | {phase} | {spent['wall']:.1f} | {spent['cpu']:.1f} | {spent['trusted_cpu']:.1f} | "
              f"{spent['cpu'] / imp_cpu:.2f}x |")
    for problem, info in sorted(results["problems"].items()):
        costs = (info.get("costs") or {}).values()
        print(f"| {problem} | all of it | {info.get('seconds', 0):.1f} | {sum(c.get('cpu') or 0 for c in costs):.1f} | "
              f"{sum(c.get('trusted_cpu') or 0 for c in costs):.1f} | "
              f"{sum(c.get('cpu') or 0 for c in costs) / imp_cpu:.2f}x |")
    print(f"| all | the grade command (its own clock and rusage) | {g_wall:.1f} | {g_cpu:.1f} | - | "
          f"{g_cpu / imp_cpu:.2f}x |")
    if gs is not None:
        gs_wall, gs_cpu, gs_results = gs
        print(f"| all | a Gradescope run (run_autograder; score {gs_results.get('score', 0):g}) | "
              f"{gs_wall:.1f} | {gs_cpu:.1f} | - | {gs_cpu / imp_cpu:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
