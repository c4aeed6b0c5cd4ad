"""Grading time per problem with this tree's harness against another commit's tree.

    python dev/bench/bench_harness.py [--baseline COMMIT] [--problem N ...] [--repeat R]

Runs `pytest tests/problem_N -m "not slow and not e2e"` on the reference in both trees,
interleaved (baseline, kit, baseline, kit, ...), and prints wall and CPU seconds (user + sys
of pytest and its children) and the kit/baseline ratios. The baseline tree is
`git archive COMMIT` (default: 6186385, before the per-part harness) in a temporary folder,
run with this tree's Python; both read the data sets from the same place. Absolute seconds
depend on the machine's load: compare the ratios (CPU seconds depend less on it).
"""
import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_run(tree: Path, problem: int) -> tuple[float, float, int]:
    """(wall seconds, CPU seconds, exit code) of one grading run."""
    env = dict(os.environ, KIT_DATASETS=os.environ.get("KIT_DATASETS", str(REPO_ROOT.parent / "shared" / "datasets")))
    t0, cpu0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run([sys.executable, "-m", "pytest", f"tests/problem_{problem}", "-q",
                           "-m", "not slow and not e2e", "-p", "no:randomly"],
                          cwd=tree, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, _children_cpu() - cpu0, proc.returncode


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="commit to compare with (e.g. a release tag)")
    parser.add_argument("--problem", type=int, action="append", choices=(1, 2, 3))
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-harness-") as tmp:
        base = Path(tmp) / "baseline"
        base.mkdir()
        archive = subprocess.run(["git", "archive", args.baseline], cwd=REPO_ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
        print(f"{'problem':<9}{'base wall':>10}{'kit wall':>10}{'ratio':>7}{'base cpu':>10}{'kit cpu':>9}"
              f"{'ratio':>7}   exit codes")
        for problem in args.problem or (1, 2, 3):
            for _ in range(args.repeat):
                tb, cb, rb = timed_run(base, problem)
                tk, ck, rk = timed_run(REPO_ROOT, problem)
                print(f"{problem:<9}{tb:>10.1f}{tk:>10.1f}{tk / tb:>7.2f}{cb:>10.1f}{ck:>9.1f}{ck / cb:>7.2f}"
                      f"   {rb} / {rk}", flush=True)


if __name__ == "__main__":
    main()
