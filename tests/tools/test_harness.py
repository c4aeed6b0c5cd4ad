"""Tests of the grading harness: kit roots, module separation, broken submissions, scores."""
import json
import shutil
import subprocess
import sys

import pytest

import kit
from kit import REPO_ROOT, load


def test_the_two_utils_modules_stay_apart():
    u1, u2 = load(1, "utils"), load(2, "utils")
    assert hasattr(u1, "generate_data_lin") and not hasattr(u2, "generate_data_lin")
    assert hasattr(u2, "LABELS") and not hasattr(u1, "LABELS")
    assert "utils" not in sys.modules or sys.modules["utils"] not in (u1._module(), u2._module())


def test_given_files_come_from_the_repository_and_graded_from_the_kit_root(tmp_path, monkeypatch):
    fake = tmp_path / "kit"
    (fake / "Problem_1").mkdir(parents=True)
    (fake / "Problem_1" / "svm_tf.py").write_text("from utils import generate_data_lin\nWHO = 'kit'\n")
    (fake / "Problem_1" / "utils.py").write_text("raise RuntimeError('a submission edited utils.py')\n")
    monkeypatch.setattr(kit, "KIT_ROOT", fake)
    monkeypatch.setattr(kit, "_cache", {})
    svm_tf = load(1, "svm_tf")
    assert svm_tf.WHO == "kit"
    assert svm_tf.generate_data_lin is load(1, "utils").generate_data_lin
    assert str(load(1, "utils")._module().__file__).startswith(str(REPO_ROOT))


def make_kit(tmp_path, svm_source):
    root = tmp_path / "submission"
    shutil.copytree(REPO_ROOT / "Problem_1", root / "Problem_1",
                    ignore=shutil.ignore_patterns("__pycache__", "*.npz", "hog_model"))
    (root / "Problem_1" / "svm_tf.py").write_text(svm_source)
    return root


def run_suite(root, *extra, results=None):
    args = [sys.executable, "-m", "pytest", "tests/problem_1/test_svm.py", "tests/problem_1/test_given.py",
            "-q", f"--kit-root={root}", *extra]
    if results:
        args.append(f"--results-json={results}")
    return subprocess.run(args, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("source, expected", [
    ("import tensorflow as tf\ndef broken(:\n    pass\n", "SyntaxError"),
    ("raise RuntimeError('boom at import')\n", "boom at import"),
    ("import sys\nsys.exit(3)\n", "SystemExit"),
])
def test_a_submission_that_does_not_import_fails_only_its_own_tests(tmp_path, source, expected):
    results = tmp_path / "results.json"
    proc = run_suite(make_kit(tmp_path, source), results=results)
    out = proc.stdout
    assert "score by handout part" in out, out[-3000:]
    data = json.loads(results.read_text())
    graded = [v for v in data.values() if v["part"]]
    assert graded and all(v["outcome"] == "failed" for v in graded)
    assert all("Could not import" in v["message"] and expected in v["message"] for v in graded)
    # Tests that do not need svm_tf.py still run and pass.
    others = [f"tests/problem_1/test_given.py::{name}" for name in
              ("test_linear_blobs", "test_non_linear_labels_follow_the_quadratic_form",
               "test_basis_data_sets")]
    assert all(data[k]["outcome"] == "passed" for k in others)


def test_a_submission_that_hangs_times_out_once(tmp_path):
    results = tmp_path / "results.json"
    proc = run_suite(make_kit(tmp_path, "while True:\n    pass\n"), "--timeout=5", results=results)
    data = json.loads(results.read_text())
    graded = [v for v in data.values() if v["part"]]
    assert graded and all(v["outcome"] == "failed" for v in graded), proc.stdout[-2000:]
    assert sum("Timeout" in v["message"] for v in data.values()) >= 1
    # The hang is paid once: later tests reuse the failed import.
    assert all("Could not import" in v["message"] or "Timeout" in v["message"] for v in graded)


def test_score_table_and_gradescope_json(tmp_path):
    out_json = tmp_path / "gs.json"
    proc = run_suite(REPO_ROOT, f"--gradescope-json={out_json}")
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "score by handout part" in proc.stdout and "1.vi" in proc.stdout
    gs = json.loads(out_json.read_text())
    assert gs["score"] == sum(t["max_score"] for t in gs["tests"]) > 0
    assert all(t["name"].startswith(("1.ii", "1.vi")) for t in gs["tests"])


def test_kit_root_must_hold_a_problem(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", f"--kit-root={tmp_path}",
                           "tests/problem_1/test_given.py"], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode != 0 and "holds no Problem_1/2/3 folder" in proc.stderr + proc.stdout
