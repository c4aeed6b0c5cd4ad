"""Benchmark: `python svm_tf.py --type hog` end to end, next to scikit-learn's LinearSVC.

    python dev/bench/bench_svm_hog.py [--data PATH]

Runs the real command (in a scratch copy of Problem_1, so no output lands in the kit) and,
in the same run, LinearSVC on the same HOG features; prints a markdown table.
"""
import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from problem_1 import bars_p1  # noqa: E402  (the tests' bars)

DEFAULT_DATA = ROOT.parent / "shared" / "datasets" / "P1_pedestrians" / "pedestrian_dataset.npz"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="pedestrian_dataset.npz")
    args = parser.parse_args()
    data = Path(args.data).resolve()
    if not data.is_file():
        sys.exit(f"error: {data} not found (pass --data PATH)")

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "Problem_1"
        shutil.copytree(ROOT / "Problem_1", work, ignore=shutil.ignore_patterns("hog_model", "*.npz"))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "svm_tf.py", "--type", "hog", "--data", str(data)],
                              cwd=work, capture_output=True, text=True,
                              env={"TF_CPP_MIN_LOG_LEVEL": "2", "MPLBACKEND": "Agg",
                                   "PATH": "/usr/bin:/bin"})
        kit_seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            sys.exit(f"svm_tf.py failed:\n{proc.stderr[-3000:]}")
        kit_accuracy = float(re.search(r"Test accuracy: ([\d.]+)%", proc.stdout).group(1))

        sys.path.insert(0, str(work))
        from HOG import hog_descriptor  # the kit's HOG, so both classifiers see the same features
        from sklearn.svm import LinearSVC
        t0 = time.perf_counter()
        with np.load(data) as f:
            d = {k: f[k] for k in f.files}

        def split(name):
            x = np.asarray(hog_descriptor(np.concatenate([d[name + "_pos"], d[name + "_neg"]])))
            y = np.r_[np.ones(len(d[name + "_pos"])), -np.ones(len(d[name + "_neg"]))]
            return x, y
        (x_train, y_train), (x_test, y_test) = split("train"), split("test")
        clf = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(x_train, y_train)
        svc_accuracy = 100.0 * np.mean(clf.predict(x_test) == y_test)
        svc_seconds = time.perf_counter() - t0

    print("| run | seconds | test accuracy |")
    print("| --- | ---: | ---: |")
    print(f"| `python svm_tf.py --type hog` (600 epochs, whole command) | {kit_seconds:.1f} | {kit_accuracy:.2f}% |")
    print(f"| LinearSVC(hinge, C=1) on the same HOG features (HOG + fit) | {svc_seconds:.1f} | {svc_accuracy:.2f}% |")
    print(f"\nAccuracy gap: {kit_accuracy - svc_accuracy:+.2f} points (the 1.ix end-to-end check's bar: "
          f"-{bars_p1.HOG_MARGIN:g} points, see docs/thresholds.md); "
          f"command time {kit_seconds:.1f} s (bar: <= 30 s on 2 cores), "
          f"{kit_seconds / svc_seconds:.1f}x LinearSVC's (absolute seconds grow with machine load).")


if __name__ == "__main__":
    main()
