"""grader/commands/grade_all.py on a tiny class in Gradescope's "Export Submissions" layout: the
reference, the starter, a single-mistake mutant and a broken zip, Problem 1 only, on the
same fast subset of tests as test_autograder.py; then a resumed run."""
import csv
import json
import os
import subprocess
import sys

import pytest

from grader import kit

from grader.commands import make_starter
from dev import gate
REPO = kit.REPO_ROOT
# The same fast subset and mutant as test_autograder.py: 1.ii (SVM.call) and 1.vi.
ONLY = "test_call_shapes_and_labels or test_basis_function_makes_data_separable"
MUTANT_CIRCLE = "x = np.asarray(x, dtype=np.float32)\nphi = x   # forgot the feature that separates"


def with_region(where: str, body: str) -> str:
    """Problem_1/svm_tf.py of the reference with the code of region `where` replaced by `body`
    (the gate's own splice: the region keeps its part label, as a student's would)."""
    rel = "Problem_1/svm_tf.py"
    files = {rel: (REPO / rel).read_text(encoding="utf-8")}
    return gate.apply_regions(files, {f"{rel}:{where}": body})[rel]

METADATA = """\
submission_101:
  :submitters:
  - :name: Ada Lovelace
    :sid: '1001'
    :email: ada@example.edu
  :created_at: 2026-01-10 12:00:00.000000000 -08:00
  :score: 0.0
submission_102:
  :submitters:
  - :name: Alan Turing
    :sid: '1002'
    :email: alan@example.edu
  - :name: Grace Hopper
    :sid: '1003'
    :email: grace@example.edu
  :created_at: 2026-01-11 09:30:00.000000000 -08:00
submission_103:
  :submitters:
  - :name: Edsger Dijkstra
    :sid: '1004'
    :email: edsger@example.edu
submission_104:
  :submitters:
  - :name: Barbara Liskov
    :sid: '1005'
    :email: barbara@example.edu
"""


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def _grade_all(src, out, *extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    return subprocess.run([sys.executable, str(REPO / "grader" / "commands" / "grade_all.py"), str(src), "--out", str(out),
                           "--jobs", "2", "--problems", "1", "--only", ONLY, *extra],
                          capture_output=True, text=True, timeout=900, env=env)


@pytest.mark.slow
def test_grade_all_on_a_gradescope_export_and_resume(tmp_path):
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    ref = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    src = tmp_path / "export"
    _write(src / "submission_metadata.yml", METADATA)
    _write(src / "submission_101" / "svm_tf.py", ref)                                    # loose file
    _write(src / "submission_102" / "Problem_1" / "svm_tf.py",
           make_starter.strip_source(ref, "Problem_1/svm_tf.py")[0])                     # the starter
    _write(src / "submission_103" / "hw1" / "Problem_1" / "svm_tf.py",
           with_region("circle_phi", MUTANT_CIRCLE))                                     # nested mutant
    (src / "submission_104").mkdir()
    (src / "submission_104" / "submission.zip").write_bytes(b"PK\x03\x04 truncated upload")  # broken

    out = tmp_path / "grades"
    proc = _grade_all(src, out)
    assert proc.returncode == 0, f"grade_all.py exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr[-3000:]}"

    with open(out / "grades.csv", newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"submission_101", "submission_102", "submission_103", "submission_104"}, rows.keys()
    assert rows["submission_102"]["names"] == "Alan Turing; Grace Hopper", "group members come from the metadata"
    assert rows["submission_101"]["sids"] == "1001" and rows["submission_101"]["emails"] == "ada@example.edu"
    maximum = float(rows["submission_101"]["max_score"])
    assert maximum > 0 and all(float(r["max_score"]) == maximum for r in rows.values()), \
        "every submission must have the same maximum"
    assert {"1.ii", "1.vi"} <= set(next(iter(rows.values()))), "one column per part"
    ada, starter, mutant, broken = (rows[f"submission_10{i}"] for i in (1, 2, 3, 4))
    assert float(ada["total"]) == maximum, f"the reference must get full marks: {ada}"
    assert float(starter["total"]) == 0, f"the starter must score zero: {starter}"
    assert float(mutant["1.vi"]) < float(ada["1.vi"]) and float(mutant["1.ii"]) == float(ada["1.ii"]) > 0, \
        f"the circle_phi mutant loses 1.vi only: {mutant}"
    assert float(broken["total"]) == 0 and "not a readable zip file" in broken["status"], broken

    png = (out / "scores.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000, "scores.png must be a real PNG"
    report = (out / "report.md").read_text()
    assert "4 submissions" in report
    # circle_phi's grading test failed for the starter, the mutant and the broken zip: 3/4, listed with its message
    line = next((l for l in report.splitlines() if "circle-circle_phi" in l and "inner" not in l), "")
    assert line.startswith("| 3/4 |") and "1.vi" in line, f"report row of the most failed test: {line!r}\n{report}"

    # resume: a results file that is missing or incomplete is graded again, the rest is kept
    kept = {n: (out / "results" / f"{n}.json").stat().st_mtime_ns for n in ("submission_101", "submission_103")}
    (out / "results" / "submission_104.json").unlink()
    (out / "results" / "submission_102.json").write_text('{"schema": "cs237b-grade/1", "complete": false}')
    proc = _grade_all(src, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 submissions already graded" in proc.stderr, proc.stderr[-2000:]
    assert kept == {n: (out / "results" / f"{n}.json").stat().st_mtime_ns for n in kept}, \
        "complete results must not be graded again"
    regraded = json.loads((out / "results" / "submission_102.json").read_text())
    assert regraded["complete"] and regraded["score"] == 0
    with open(out / "grades.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 4
