"""Benchmark of the students' self-check: `python check.py <part>` against `python -c "import
tensorflow"` on the same machine, run side by side (each command in a fresh process, the two
interleaved, the median of --repeat runs).

    python dev/bench/bench_check.py [--kit DIR] [--repeat 3] [--parts 1.ii 2.i ...]

--kit: the kit to check (default: this repository, whose parts pass; a starter kit's fail
fast). Bars: a part's check at most 3x the import of TensorFlow; Problem 2's parts, which
build stand-ins for Inception-v3, at most 5x. Prints a markdown table.
"""
import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PARTS = ["1.ii", "1.vi", "1.viii", "2.i", "2.ii", "2.iii", "2.vi", "2.vii", "2.x", "2.xii", "3.v", "3.vi"]


def seconds(cmd, cwd) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, capture_output=True, check=False)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kit", default=str(ROOT))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--parts", nargs="*", default=PARTS)
    args = parser.parse_args(argv)
    kit = Path(args.kit).resolve()
    print("| part | `import tensorflow` (s) | `python check.py <part>` (s) | ratio | bar |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for part in args.parts:
        base, check = [], []
        for _ in range(args.repeat):
            base.append(seconds([sys.executable, "-c", "import tensorflow"], kit))
            check.append(seconds([sys.executable, "check.py", part], kit))
        b, c = statistics.median(base), statistics.median(check)
        bar = 5 if part.startswith("2.") else 3
        print(f"| {part} | {b:.1f} | {c:.1f} | {c / b:.2f}x | {'<=' if c / b <= bar else 'OVER'} {bar}x |",
              flush=True)


if __name__ == "__main__":
    main()
