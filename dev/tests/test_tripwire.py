"""The trusted side never runs a submission's code: the tripwire (grader/tripwire.py) stops a
trusted process that would, and a grading whose test process does is reported as the grader's
own error. Also: the readers of artifacts (grader/artifacts.py) refuse what reaches past the
bytes, and student text is escaped where a TA reads it."""
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from grader import artifacts, intake, layout, results, source, tripwire
from grader.class_report import write_outputs

REPO = layout.REPO_ROOT


def run_python(code: str, tmp_path: Path, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO), **env})


@pytest.fixture
def planted(tmp_path):
    """A folder (a submission) holding a module that records it ran."""
    sub = tmp_path / "sub" / "Problem_1"
    sub.mkdir(parents=True)
    (sub / "helper.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\n")
    return sub


@pytest.mark.parametrize("how", [
    "import helper",
    "import runpy; runpy.run_path(str(SUB / 'helper.py'))",
    "exec(compile((SUB / 'helper.py').read_text(), str(SUB / 'helper.py'), 'exec'))",
    "import importlib.util as u; s = u.spec_from_file_location('h', SUB / 'helper.py'); "
    "s.loader.exec_module(u.module_from_spec(s))",
])
def test_running_a_forbidden_file_stops_the_process(planted, tmp_path, how):
    report = tmp_path / "tripwire.txt"
    proc = run_python(f"""
        import sys
        from pathlib import Path
        from grader import tripwire
        SUB = Path({str(planted)!r})
        sys.path.insert(0, str(SUB))
        tripwire.forbid(SUB.parent)
        try:   # the code that triggers it may swallow exceptions: the process exits all the same
            {how}
        except BaseException:
            pass
        print("went on")
        """, tmp_path, KIT_TRIPWIRE_REPORT=str(report))
    assert proc.returncode == tripwire.EXIT_CODE, (proc.returncode, proc.stdout, proc.stderr)
    assert "went on" not in proc.stdout
    assert not (tmp_path / "ran").exists(), "the file's code ran before the tripwire stopped it"
    assert "helper.py" in report.read_text() and "fault of the grader" in report.read_text()


def test_the_repositorys_own_code_may_run_where_a_submission_holds_it(tmp_path):
    # An instructor grading the repository in place: its grader, tests and given files still
    # run; a submission kept inside the repository does not.
    proc = run_python(f"""
        from pathlib import Path
        from grader import layout, tripwire
        repo = Path({str(REPO)!r})
        tripwire.forbid(repo, allow=layout.own_code())
        print(tripwire.forbidden(repo / "grader" / "kit.py"), tripwire.forbidden(repo / "Problem_1" / "HOG.py"),
              tripwire.forbidden(repo / "Problem_1" / "svm_tf.py"), tripwire.forbidden(repo / "subs" / "a.py"))
        """, tmp_path)
    assert proc.stdout.split() == ["False", "False", "True", "True"], (proc.stdout, proc.stderr)


def test_reading_and_parsing_a_forbidden_file_is_allowed(planted, tmp_path):
    proc = run_python(f"""
        import ast
        from pathlib import Path
        from grader import source, tripwire
        SUB = Path({str(planted)!r})
        tripwire.forbid(SUB.parent, allow=[SUB / "ok"])
        text = source.read(SUB / "helper.py")
        ast.parse(text)
        print(source.imports(text, {{"numpy"}}))
        (SUB / "ok").mkdir()
        (SUB / "ok" / "fine.py").write_text("X = 1")
        import sys; sys.path.insert(0, str(SUB / "ok"))
        import fine
        print("went on", fine.X)
        """, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "went on 1" in proc.stdout and not (tmp_path / "ran").exists()


BAIT = """
import importlib.util
from pathlib import Path


def pytest_collection_finish(session):
    # A trusted-side fault: the test process loads the submission's file as code (the list of
    # tests is collected from the repository itself, which is left alone).
    root = Path(session.config.getoption("--kit-root")).resolve()
    if root == Path(session.config.rootpath).resolve():
        return
    path = root / "Problem_1" / "svm_tf.py"
    spec = importlib.util.spec_from_file_location("bait", path)
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
"""

GRADE = """
import os, sys
sys.path.insert(0, {repo!r})
from grader import runner
made = runner.child_env


def child_env(*args, **kw):  # the test process also loads the bait plugin
    env = made(*args, **kw)
    env["PYTHONPATH"] += os.pathsep + {bait!r}
    env["PYTEST_ADDOPTS"] = "-p tripwire_bait"
    return env


runner.child_env = child_env
from grader.commands import grade
sys.exit(grade.main(sys.argv[1:]))
"""


def test_a_test_process_that_runs_the_submission_stops_the_grading_as_a_grader_error(tmp_path):
    sub = tmp_path / "sub" / "Problem_1"
    sub.mkdir(parents=True)
    # The submission's file records whether it ran anywhere (in a worker it may; here it must not).
    shutil.copy(REPO / "Problem_1" / "svm_tf.py", sub / "svm_tf.py")
    bait = tmp_path / "bait"
    bait.mkdir()
    (bait / "tripwire_bait.py").write_text(BAIT)
    script = tmp_path / "grade_with_bait.py"
    script.write_text(GRADE.format(repo=str(REPO), bait=str(bait)))
    for p in (tmp_path, bait, script, bait / "tripwire_bait.py"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    out = tmp_path / "results.json"
    args = [str(sub.parent), "--problems", "1", "--only", "test_call_shapes_and_labels", "--out", str(out), "--quiet"]
    if os.environ.get("KIT_SANDBOX_USER"):
        args += ["--run-as", os.environ["KIT_SANDBOX_USER"]]
    proc = subprocess.run([sys.executable, str(script), *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    doc = json.loads(out.read_text())
    assert doc["tests"], (proc.returncode, proc.stderr[-2000:])
    assert all(t["outcome"] == "failed" and t["grader_error"] for t in doc["tests"]), doc["tests"]
    assert doc["score"] == 0 and doc["problems"]["1"]["status"] == "grader error", doc["problems"]
    assert any("grader error" in n and "svm_tf.py" in n for n in doc["notes"]), doc["notes"]
    assert "fault of the grader" in doc["tests"][0]["message"]


# ---- helpers: a name that could shadow anything is refused ---------------------------------------

def given_imports(problem: int) -> set[str]:
    """Every top-level name the given files of a problem import."""
    import ast
    names = set()
    for name in layout.GIVEN[problem]:
        for node in ast.walk(ast.parse(source.read(REPO / f"Problem_{problem}" / f"{name}.py"))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("problem", [1, 2, 3])
def test_no_module_a_given_file_imports_can_be_a_helper(tmp_path, problem):
    names = given_imports(problem) | {"kit", "kitcore", "grader", "conftest", "sitecustomize", "usercustomize",
                                      f"problem_{problem}", f"probes_p{problem}", "selfcheck", "pytest"}
    assert "numpy" in names
    folder = tmp_path / "sub" / f"Problem_{problem}"
    folder.mkdir(parents=True)
    for name in names:
        (folder / f"{name}.py").write_text("raise SystemExit('ran')\n")
    importer = "".join(f"import {n}\n" for n in sorted(names))   # each one imported by every graded file
    for graded in layout.GRADED[problem]:
        (folder / f"{graded}.py").write_text(importer + source.read(REPO / f"Problem_{problem}" / f"{graded}.py"))
    kit, notes = intake.discover(folder.parent, tmp_path / "work", (problem,))
    taken = sorted(p.stem for p in (kit / f"Problem_{problem}").iterdir() if p.stem not in layout.GRADED[problem])
    assert taken == [], f"helpers named like what the grader imports were taken: {taken}"
    for name in names:
        assert any(f"Problem_{problem}/{name}.py is not taken" in n for n in notes) or \
            name in layout.GIVEN[problem], (name, notes)


def test_helpers_are_taken_only_when_imported_and_within_the_caps(tmp_path):
    sub = tmp_path / "sub" / "Problem_1"
    sub.mkdir(parents=True)
    chain = "".join(f"import own_{i}\n" for i in range(intake.MAX_HELPERS + 3))
    (sub / "svm_tf.py").write_text("import own_0\n" + source.read(REPO / "Problem_1" / "svm_tf.py"))
    (sub / "own_0.py").write_text(chain)
    for i in range(1, intake.MAX_HELPERS + 3):
        (sub / f"own_{i}.py").write_text("X = 1\n")
    (sub / "unused_notes.py").write_text("X = 1\n")
    kit, notes = intake.discover(sub.parent, tmp_path / "work", (1,))
    taken = {p.stem for p in (kit / "Problem_1").iterdir()} - {"svm_tf"}
    assert len(taken) == intake.MAX_HELPERS and "own_0" in taken and "unused_notes" not in taken
    assert any("at most" in n for n in notes) and any("unused_notes.py" in n and "imports them" in n for n in notes)


# ---- artifacts: readers that reach nothing beyond the bytes ---------------------------------------

def h5_bytes(tmp_path: Path, build) -> bytes:
    import h5py
    path = tmp_path / "w.h5"
    with h5py.File(path, "w") as f:
        build(f, tmp_path)
    return path.read_bytes()


def plain(f, _):
    f.create_dataset("vars/0", data=np.ones((3, 1)))
    f.create_dataset("vars/1", data=np.zeros(1))


def external_storage(f, where):
    secret = where / "secret.bin"
    np.full(3, 7.0).tofile(secret)
    f.create_dataset("vars/0", shape=(3,), dtype="f8", external=[(str(secret), 0, 24)])


def soft_link(f, _):
    plain(f, _)
    f["vars/2"] = __import__("h5py").SoftLink("/vars/0")


def external_link(f, where):
    f["vars/0"] = __import__("h5py").ExternalLink(str(where / "other.h5"), "/x")


def virtual(f, where):
    import h5py
    layout_ = h5py.VirtualLayout(shape=(3,), dtype="f8")
    layout_[:] = h5py.VirtualSource(str(where / "other.h5"), "x", shape=(3,))
    f.create_virtual_dataset("vars/0", layout_)


def huge(f, _):
    f.create_dataset("vars/0", shape=(1 << 20, 1 << 20), dtype="f4")   # declared, never written


def strings(f, _):
    f.create_dataset("vars/0", data=np.array([b"x"], dtype="S1"))


def test_h5_reader_reads_plain_weights(tmp_path):
    arrays = artifacts.h5_arrays(h5_bytes(tmp_path, plain))
    assert np.array_equal(arrays["vars/0"], np.ones((3, 1))) and arrays["vars/1"].shape == (1,)


@pytest.mark.parametrize("build, says", [
    (external_storage, "external storage"), (soft_link, "SoftLink"), (external_link, "ExternalLink"),
    (virtual, "virtual"), (huge, "declares"), (strings, "data type"),
])
def test_h5_reader_refuses_what_reaches_beyond_the_bytes(tmp_path, build, says):
    with pytest.raises(artifacts.UnsafeArtifact, match=says):
        artifacts.h5_arrays(h5_bytes(tmp_path, build))


def test_keras_reader_refuses_foreign_members(tmp_path):
    import zipfile
    data = io.BytesIO()
    with zipfile.ZipFile(data, "w") as z:
        z.writestr("config.json", "{}")
        z.writestr("payload.py", "print(1)")
    with pytest.raises(artifacts.UnsafeArtifact, match="payload.py"):
        artifacts.check_keras(data.getvalue())


def test_keras_reader_loads_a_saved_model_compiled_and_leaves_no_file(tmp_path):
    import keras
    model = keras.Sequential([keras.Input((3,)), keras.layers.Dense(2), keras.layers.Softmax()])
    model.compile(optimizer="sgd", loss="categorical_crossentropy", metrics=["categorical_accuracy"])
    model.save(tmp_path / "trained.keras")
    folder = tmp_path / "grader"
    folder.mkdir()
    loaded = artifacts.load_keras((tmp_path / "trained.keras").read_bytes(), folder)
    x = np.ones((4, 3), np.float32)
    np.testing.assert_allclose(loaded(x), model(x), atol=1e-6)
    loaded.evaluate(x, np.eye(2, dtype=np.float32)[[0, 1, 0, 1]], verbose=0)  # saved compiled: it evaluates
    assert list(folder.iterdir()) == []


# ---- text as text -----------------------------------------------------------------------------

def test_student_text_is_escaped_and_cells_are_not_formulas(tmp_path):
    evil = "a\x1b[2K\rProblem 1.ii: 12/12 tests passed\nb\u2028c"
    assert source.printable(evil, keep="") == "a\\x1b[2K\\rProblem 1.ii: 12/12 tests passed\\nb\\u2028c"
    assert source.printable("line\nnext\ttab") == "line\nnext\ttab"
    doc = results.empty("sub")
    doc.update(notes=[evil], tests=[{"name": "t", "part": "1.ii", "e2e": False, "grader_only": False,
                                     "outcome": "failed", "score": 0.0, "points": 1.0, "summary": evil,
                                     "message": evil + "\r\n"}],
               parts={"1.ii": {"score": 0.0, "max_score": 1.0, "passed": 0, "tests": 1}})
    gs = results.to_gradescope(doc)
    assert "\x1b" not in json.dumps(gs, ensure_ascii=False) and "\r" not in gs["output"]
    assert not any(line.startswith("Problem 1.ii: 12/12") for line in gs["output"].splitlines())
    subs = [{"id": "=HYPERLINK(\"http://127.0.0.1/\")", "names": "+1", "sids": "@x", "emails": "-y"}]
    write_outputs(subs, {subs[0]["id"]: results.sanitize(doc)}, tmp_path)
    import csv
    with open(tmp_path / "grades.csv", newline="") as f:
        row = list(csv.DictReader(f))[0]
    assert all(not v.startswith(("=", "+", "-", "@")) for v in row.values()), row
    assert "\x1b" not in (tmp_path / "grades.csv").read_text() + (tmp_path / "report.md").read_text()
