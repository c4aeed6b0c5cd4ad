"""grader/commands/grade_all.py on a tiny class in Gradescope's "Export Submissions" layout: the
reference, the starter, a single-mistake mutant and a broken zip, Problem 1 only, on the
same fast subset of tests as test_autograder.py; then a resumed run; then the class in two
shards, merged into the same grades.csv. Fast: the shards' merge (grader/class_report.py) on
made-up results, and the command line."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from grader import class_report, kit
from grader.commands import grade_all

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
    return subprocess.run([sys.executable, str(REPO / "grader" / "commands" / "grade_all.py"), str(src), "--out-dir", str(out),
                           "--jobs", "2", "--problems", "1", "--only", ONLY, *extra],
                          capture_output=True, text=True, timeout=900, env=env)


def _class(src):
    """The tiny class: the reference, the starter, a nested mutant and a broken zip."""
    ref = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    _write(src / "submission_metadata.yml", METADATA)
    _write(src / "submission_101" / "svm_tf.py", ref)                                    # loose file
    _write(src / "submission_102" / "Problem_1" / "svm_tf.py",
           make_starter.strip_source(ref, "Problem_1/svm_tf.py")[0])                     # the starter
    _write(src / "submission_103" / "hw1" / "Problem_1" / "svm_tf.py",
           with_region("circle_phi", MUTANT_CIRCLE))                                     # nested mutant
    (src / "submission_104").mkdir()
    (src / "submission_104" / "submission.zip").write_bytes(b"PK\x03\x04 truncated upload")  # broken


@pytest.fixture(scope="module")
def graded_class(tmp_path_factory):
    """The class graded by one run: (the export, the output folder, its grades.csv as written)."""
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    tmp = tmp_path_factory.mktemp("class")
    src, out = tmp / "export", tmp / "grades"
    _class(src)
    proc = _grade_all(src, out)
    assert proc.returncode == 0, f"grade-all exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr[-3000:]}"
    return src, out, (out / "grades.csv").read_text(encoding="utf-8")


@pytest.mark.slow
def test_grade_all_on_a_gradescope_export_and_resume(graded_class):
    src, out, _ = graded_class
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


@pytest.mark.slow
def test_a_class_in_two_shards_merges_into_the_same_grades(graded_class, tmp_path):
    src, _, one_run = graded_class
    shards = [tmp_path / "shard-1", tmp_path / "shard-2"]
    for k, out in enumerate(shards, 1):
        proc = _grade_all(src, out, "--shard", f"{k}/2")
        assert proc.returncode == 0, f"shard {k}/2 exited {proc.returncode}:\n{proc.stderr[-3000:]}"
        assert not (out / "grades.csv").exists(), "a shard writes no class outputs"
    graded = [sorted(p.stem for p in (d / "results").glob("*.json")) for d in shards]
    assert graded == [["submission_101"], ["submission_102", "submission_103", "submission_104"]], \
        f"each submission in the shard of its name's hash: {graded}"
    proc = _grade_all(src, shards[0], "--shard", "1/2")       # resumes: nothing to grade again
    assert proc.returncode == 0 and "1 submissions already graded" in proc.stderr, proc.stderr[-2000:]

    merged = tmp_path / "class"
    proc = _run_grade_all("--merge", str(shards[0]), "--out-dir", str(tmp_path / "half"))
    assert proc.returncode == 2 and "shard 2/2 missing" in proc.stderr, proc.stderr
    proc = _run_grade_all("--merge", *map(str, shards), "--out-dir", str(merged))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (merged / "grades.csv").read_text(encoding="utf-8") == one_run, \
        "the shards' merge must write the grades.csv of one run over the whole class"
    assert sorted(p.stem for p in (merged / "results").glob("*.json")) == sum(graded, [])
    assert (merged / "scores.png").is_file() and "# Grading report: 4 submissions" in (merged / "report.md").read_text()


def _run_grade_all(*args):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    return subprocess.run([sys.executable, "-m", "grader", "grade-all", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300, env=env)


# --------------------------------------------------------------------------- fast
def _results(score: float, failing: str | None = None) -> dict:
    tests = [{"name": "tests/problem_1/t.py::test_a", "part": "1.ii", "e2e": False,
              "outcome": "failed" if failing else "passed", "summary": failing or ""}]
    return {"schema": "cs237b-grade/1", "complete": True, "setup_error": None, "notes": [], "warnings": [],
            "parts": {"1.ii": {"score": score, "max_score": 2.0}}, "e2e": {}, "tests": tests,
            "score": score, "max_score": 2.0, "manifest_digest": "d"}


def test_the_merge_of_shards_writes_what_one_run_writes(tmp_path):
    subs = [{"id": f"s{i}", "path": f"/class/s{i}", "names": f"N{i}", "sids": str(i), "emails": ""}
            for i in range(9)]
    results = {s["id"]: _results(2.0 * (i % 2), None if i % 2 else f"wrong {i % 3}") for i, s in enumerate(subs)}
    one = tmp_path / "one"
    one.mkdir()
    class_report.write_outputs(subs, dict(reversed(results.items())), one)   # any order of grading
    dirs = [tmp_path / f"shard-{k}" for k in (1, 2, 3)]
    for k, d in enumerate(dirs, 1):
        for s in subs:
            if class_report.shard_of(s, 3) == k:
                (d / "results").mkdir(parents=True, exist_ok=True)
                (d / "results" / f"{s['id']}.json").write_text(json.dumps(results[s["id"]]))
        d.mkdir(exist_ok=True)
        class_report.write_shard_record(d, k, 3, subs, "d", finished=True)
    assert all(any((d / "results").glob("*.json")) for d in dirs), "every shard holds some of the class"
    merged = tmp_path / "merged"
    class_report.merge(dirs, merged)
    for name in ("grades.csv", "report.md", "scores.png"):
        assert (merged / name).read_bytes() == (one / name).read_bytes(), f"{name} differs from one run's"

    class_report.write_shard_record(dirs[2], 3, 3, subs, "d", finished=False)
    with pytest.raises(class_report.MergeError, match="shard 3/3 .* has not finished"):
        class_report.merge(dirs, tmp_path / "again")
    class_report.write_shard_record(dirs[2], 3, 3, subs, "other", finished=True)
    with pytest.raises(class_report.MergeError, match="another test list"):
        class_report.merge(dirs, tmp_path / "again")
    with pytest.raises(class_report.MergeError, match="shard 3/3 missing"):
        class_report.merge(dirs[:2], tmp_path / "again")


def test_a_submission_keeps_its_shard_when_others_join():
    """The shard is a hash of the name alone: not of the place in the list (a late submission
    moves no other), nor of the folder (machines mount the class elsewhere). Pinned: a change
    of the hash would move submissions between the shards of a run being resumed."""
    assert [class_report.shard_of({"path": f"/class/submission_10{i}"}, 2) for i in range(1, 6)] == [1, 2, 2, 2, 2]
    subs = [{"path": f"/class/submission_{i}"} for i in range(200)]
    assert {class_report.shard_of(s, 4) for s in subs} == {1, 2, 3, 4}
    assert [class_report.shard_of(s, 4) for s in subs] == \
        [class_report.shard_of({"path": "/elsewhere/" + Path(s["path"]).name}, 4) for s in subs]


@pytest.mark.parametrize("argv, says", [
    (["class", "--out", "grades"], "grader grade-all: grade-all writes a folder: use --out-dir DIR"),
    (["class", "--out=grades"], "grader grade-all: grade-all writes a folder: use --out-dir DIR"),
])
def test_the_old_out_stops_with_one_line(argv, says, capsys):
    with pytest.raises(SystemExit) as exit_:
        grade_all.main(argv)
    assert exit_.value.code == 2 and capsys.readouterr().err.strip() == says


def test_the_command_line():
    args = grade_all.parse_args(["class", "--out-dir", "g", "-j", "3", "-p", "3,1", "--shard", "2/5"])
    assert (args.jobs, args.problems, args.shard) == (3, "1,3", (2, 5))
    assert grade_all.parse_args(["--merge", "a", "b", "--out-dir", "g"]).merge == ["a", "b"]
    for bad in (["class", "--out-dir", "g", "--shard", "6/5"], ["class", "--out-dir", "g", "-p", "4"],
                ["class", "--merge", "a", "--out-dir", "g"], ["--out-dir", "g"]):
        with pytest.raises(SystemExit):
            grade_all.parse_args(bad)


def _sharded(tmp_path, n=3):
    """Nine made-up submissions graded in n finished shards, one folder each: (subs, folders)."""
    subs = [{"id": f"s{i}", "path": f"/class/s{i}", "names": "", "sids": "", "emails": ""} for i in range(9)]
    dirs = [tmp_path / f"shard-{k}" for k in range(1, n + 1)]
    for k, d in enumerate(dirs, 1):
        (d / "results").mkdir(parents=True)
        for s in subs:
            if class_report.shard_of(s, n) == k:
                (d / "results" / f"{s['id']}.json").write_text(json.dumps(_results(2.0)))
        class_report.write_shard_record(d, k, n, subs, "d", finished=True)
    return subs, dirs


def test_a_merge_that_lacks_a_result_names_the_shard_and_writes_no_grades(tmp_path, capsys):
    subs, dirs = _sharded(tmp_path)
    lost = next(s["id"] for s in subs if class_report.shard_of(s, 3) == 2)
    (dirs[1] / "results" / f"{lost}.json").unlink()     # a shard's folder cleaned by hand, say
    out = tmp_path / "class"
    assert grade_all.main(["--merge", *map(str, dirs), "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"the results of {lost} (shard 2/3) cannot be read" in err and "--shard 2/3" in err, err
    # unfinished and missing shards: named, and no grades.csv either
    class_report.write_shard_record(dirs[0], 1, 3, subs, "d", finished=False)
    assert grade_all.main(["--merge", *map(str, dirs), "--out-dir", str(out)]) == 2
    assert grade_all.main(["--merge", str(dirs[2]), "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert "shard 1/3 (in" in err and "has not finished" in err and "shard 1/3, 2/3 missing" in err, err
    assert not (out / "grades.csv").exists(), "a merge that fails writes no grades.csv"


def test_a_merge_warns_of_submissions_not_completely_graded(tmp_path, capsys):
    """A shard that finished may hold a grading that did not (a grade killed by the OOM killer):
    the merge keeps the row, as one run would, and says which and what to do."""
    subs, dirs = _sharded(tmp_path)
    killed = next(s["id"] for s in subs if class_report.shard_of(s, 3) == 3)
    (dirs[2] / "results" / f"{killed}.json").write_text(json.dumps(
        {**_results(0.0), "complete": False, "setup_error": "grader grade failed (exit -9): "}))
    out = tmp_path / "class"
    assert grade_all.main(["--merge", *map(str, dirs), "--out-dir", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"1 submission(s) not completely graded, with 0 points in grades.csv: {killed};" in err, err
    assert "--shard K/N commands again" in err
    with open(out / "grades.csv", newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    assert len(rows) == 9 and rows[killed]["status"].startswith("setup error: grader grade failed"), rows[killed]
    _sharded(tmp_path / "fine")
    assert grade_all.main(["--merge", *map(str, (tmp_path / "fine").glob("shard-*")),
                           "--out-dir", str(tmp_path / "fine-class")]) == 0
    assert "not completely graded" not in capsys.readouterr().err


def test_a_shard_run_again_grades_only_what_it_lacks(tmp_path, monkeypatch):
    """A shard's rerun (its task cancelled, its node rebooted) grades only its own submissions
    whose results are not complete: not those graded before, not another shard's."""
    src = tmp_path / "class"
    for i in range(9):
        (src / f"s{i}").mkdir(parents=True)
    src.chmod(0o700)
    graded = []

    def grade_one(sub, out, manifest_path, args):
        graded.append(sub["id"])
        out.write_text(json.dumps(_results(2.0)))
        return _results(2.0)

    monkeypatch.setattr(grade_all, "_grade_one", grade_one)
    monkeypatch.setattr(grade_all, "check_setup", lambda problems: None)
    monkeypatch.setattr(grade_all, "build_manifest", lambda only: {"digest": "d", "tests": []})
    monkeypatch.setattr(grade_all.tripwire, "forbid", lambda *paths, allow=(): None)
    subs = grade_all.find_submissions(src)
    mine = [s["id"] for s in subs if class_report.shard_of(s, 3) == 3]
    assert len(mine) >= 3, mine
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    # as the cancelled task left it: one graded, one interrupted, its record unfinished
    (out / "results" / f"{mine[0]}.json").write_text(json.dumps(_results(2.0)))
    (out / "results" / f"{mine[1]}.json").write_text(json.dumps(
        {**_results(0.0), "complete": False, "notes": ["grading was interrupted"]}))
    class_report.write_shard_record(out, 3, 3, subs, "d", finished=False)
    argv = [str(src), "--out-dir", str(out), "--shard", "3/3", "-j", "1", "-p", "1"]
    assert grade_all.main(argv) == 0
    assert sorted(graded) == sorted(mine[1:]), f"shard 3/3 is {mine}; graded {graded}"
    assert json.loads((out / "shard-3-of-3.json").read_text())["finished"] is True
    assert sorted(p.stem for p in (out / "results").glob("*.json")) == sorted(mine)
    graded.clear()
    assert grade_all.main(argv) == 0 and graded == [], "a finished shard's rerun grades nothing"
