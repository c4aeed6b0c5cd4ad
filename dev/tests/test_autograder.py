"""grader/commands/grade.py, grader/commands/make_autograder.py and the real run_autograder against a simulated
/autograder root (AUTOGRADER_ROOT).

The runs grade Problem 1 only, on a subset of its tests (grade.py's hidden --only, a pytest
-k expression) that covers two parts, so the three submissions (reference, generated
starter, single-mistake mutant) and the hang/exit case fit in about three minutes on 2 cores.
"""
import ast
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from grader import kit

from grader import intake, setup_checks
from grader.commands import grade
from grader.layout import DATA, GRADED
from grader.results import merge, to_gradescope
from grader.commands import make_autograder
from grader.commands import make_starter
from dev import gate
from grader.pipes import CappedReader
from grader.sandbox import limits

REPO = kit.REPO_ROOT
# Two parts of Problem 1: 1.ii (SVM.call) and 1.vi (both basis functions), fast tests only.
ONLY = "test_call_shapes_and_labels or test_basis_function_makes_data_separable"

GRADESCOPE_SCHEMA = {
    "type": "object",
    "required": ["score", "execution_time", "output", "tests"],
    "properties": {
        "score": {"type": "number"},
        "execution_time": {"type": "number"},
        "output": {"type": "string"},
        "visibility": {"enum": ["hidden", "after_due_date", "after_published", "visible"]},
        "stdout_visibility": {"enum": ["hidden", "after_due_date", "after_published", "visible"]},
        "tests": {"type": "array", "items": {
            "type": "object",
            "required": ["name", "score", "max_score", "status", "output", "visibility"],
            "additionalProperties": False,
            "properties": {
                "name": {"type": "string", "minLength": 1},
                "score": {"type": "number", "minimum": 0},
                "max_score": {"type": "number", "minimum": 0},
                "status": {"enum": ["passed", "failed"]},
                "output": {"type": "string"},
                "visibility": {"enum": ["hidden", "after_due_date", "after_published", "visible"]},
            }}},
    },
}


def with_region(where: str, body: str) -> str:
    """Problem_1/svm_tf.py of the reference with the code of region `where` replaced by `body`
    (the gate's own splice: the region keeps its part label, as a student's would)."""
    rel = "Problem_1/svm_tf.py"
    files = {rel: (REPO / rel).read_text(encoding="utf-8")}
    return gate.apply_regions(files, {f"{rel}:{where}": body})[rel]


MUTANT_CIRCLE = "x = np.asarray(x, dtype=np.float32)\nphi = x   # forgot the feature that separates"


# --------------------------------------------------------------------------- fast checks
def test_every_data_set_the_tests_read_is_checked_before_grading():
    for path in sorted(REPO.glob("tests/problem_*/*.py")):
        problem = int(path.parent.name.split("_")[1])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "shared_dataset":
                rel = "/".join(a.value for a in node.args if isinstance(a, ast.Constant))
                assert any(rel.startswith(d) or d.startswith(rel) for d in DATA[problem]), \
                    f"{path.name} reads {rel}, which grader/commands/grade.py's DATA[{problem}] does not check"


def _zip(path: Path, files: dict) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return path


@pytest.mark.parametrize("layout, files, found", [
    ("kit layout", {"Problem_1/svm_tf.py": "A", "Problem_3/A2C.py": "C"}, {"Problem_1/svm_tf.py", "Problem_3/A2C.py"}),
    ("loose files", {"svm_tf.py": "A", "retrain.py": "B", "notes.txt": "x"}, {"Problem_1/svm_tf.py", "Problem_2/retrain.py"}),
    ("nested zip", {"hw1/Problem_2/detect.py": "D", "hw1/Problem_2/classify.py": "E", "__MACOSX/._x": ""},
     {"Problem_2/detect.py", "Problem_2/classify.py"}),
    ("nested loose", {"my work/A2C.py": "C"}, {"Problem_3/A2C.py"}),
])
def test_discovery_finds_the_graded_files(tmp_path, layout, files, found):
    sub = _zip(tmp_path / "sub.zip", files)
    root, notes = intake.discover(sub, tmp_path / "work")
    got = {p.relative_to(root).as_posix() for p in root.rglob("*.py")}
    assert got == found, f"{layout}: laid out {sorted(got)}, expected {sorted(found)}"
    assert all((root / f"Problem_{n}").is_dir() for n in (1, 2, 3)), "every Problem folder must exist"
    missing = {f"Problem_{p}/{n}.py" for p in GRADED for n in GRADED[p]} - found
    for rel in missing:
        assert any(rel in note and "zero" in note for note in notes), f"{layout}: no note names missing {rel}: {notes}"
    text = {f: (root / f).read_text() for f in found}
    assert set(text.values()) <= set(files.values()), "the files' contents must be copied unchanged"


ALL_GRADED = {f"Problem_{p}/{n}.py" for p in GRADED for n in GRADED[p]}


def _hand_in(tmp_path, files: dict, as_zip: bool, name="sub"):
    """The submission `files` (path -> text) as a zip or a folder; discover()'s (root, notes)."""
    if as_zip:
        sub = _zip(tmp_path / f"{name}.zip", files)
    else:
        sub = tmp_path / name
        for rel, text in files.items():
            (sub / rel).parent.mkdir(parents=True, exist_ok=True)
            (sub / rel).write_text(text)
    return intake.discover(sub, tmp_path / f"work-{name}")


def _laid_out(root) -> dict:
    return {p.relative_to(root).as_posix(): p.read_text() for p in root.rglob("*.py")}


@pytest.mark.parametrize("as_zip", [False, True], ids=["folder", "zip"])
@pytest.mark.parametrize("folder", ["problem_{n}", "Problem {n}", "Problem{n}", "PROBLEM_{n}", "problem-{n}",
                                    "Problem_{n}"])
def test_discovery_takes_problem_folders_named_as_students_name_them(tmp_path, folder, as_zip):
    files = {f"{folder.format(n=rel[8])}/{rel[10:]}": rel for rel in ALL_GRADED}
    root, notes = _hand_in(tmp_path, files, as_zip)
    assert _laid_out(root) == {rel: rel for rel in ALL_GRADED}, notes
    odd = [n for n in notes if "its folder is named" in n]
    if folder == "Problem_{n}":
        assert not notes, notes
    else:   # each file found in an unusual folder is named, with the folder's name
        for rel in ALL_GRADED:
            shown = f"{folder.format(n=rel[8])}/{rel[10:]}"
            assert any(n.startswith(f"{shown} graded as {rel}") and repr(folder.format(n=rel[8])) in n
                       for n in odd), (rel, notes)


@pytest.mark.parametrize("as_zip", [False, True], ids=["folder", "zip"])
@pytest.mark.parametrize("top", ["hw1", "hw1/submission", "hw1/submission/final"])
def test_discovery_finds_a_kit_nested_up_to_three_folders_deep(tmp_path, top, as_zip):
    files = {f"{top}/{rel}": rel for rel in ALL_GRADED} | {f"{top}/notes/old_A2C.txt": "x"}
    root, notes = _hand_in(tmp_path, files, as_zip)
    assert _laid_out(root) == {rel: rel for rel in ALL_GRADED}, notes
    depth = top.count("/") + 1
    for rel in ALL_GRADED:
        assert any(n.startswith(f"{top}/{rel} graded as {rel}") and f"nested {depth} folder" in n
                   and f"in {top}/" in n for n in notes), (rel, notes)
    deeper, more = _hand_in(tmp_path, {f"a/{top}/{rel}": rel for rel in ALL_GRADED}, as_zip, "deeper")
    if depth == 3:   # four folders deep: not looked for, and every file says it is missing
        assert not _laid_out(deeper) and all(any(rel in n and "zero" in n for n in more) for rel in ALL_GRADED)


@pytest.mark.parametrize("as_zip", [False, True], ids=["folder", "zip"])
def test_discovery_takes_graded_files_whose_names_differ_in_case(tmp_path, as_zip):
    files = {"Problem_1/SVM_tf.py": "1", "problem_2/Retrain.py": "2r", "Problem_2/CLASSIFY.PY": "2c",
             "work/detect.py": "2d", "Problem_3/A2c.py": "3"}
    root, notes = _hand_in(tmp_path, files, as_zip)
    assert _laid_out(root) == {"Problem_1/svm_tf.py": "1", "Problem_2/retrain.py": "2r",
                               "Problem_2/classify.py": "2c", "Problem_2/detect.py": "2d",
                               "Problem_3/A2C.py": "3"}, notes
    for shown, rel in (("Problem_1/SVM_tf.py", "Problem_1/svm_tf.py"), ("Problem_3/A2c.py", "Problem_3/A2C.py"),
                       ("problem_2/Retrain.py", "Problem_2/retrain.py"),
                       ("Problem_2/CLASSIFY.PY", "Problem_2/classify.py")):
        assert any(n.startswith(f"{shown} graded as {rel}") and f"spelled {shown.split('/')[1]}" in n
                   for n in notes), (shown, notes)
    assert any(n.startswith("work/detect.py graded as Problem_2/detect.py (a loose file; nested 1 folder")
               for n in notes), notes


def test_discovery_of_two_candidates_for_one_file_says_which_and_why(tmp_path):
    cases = [  # (files, taken, why)
        ({"Problem_1/svm_tf.py": "A", "problem_1/SVM_tf.py": "B"}, "A", "its folder is named exactly so"),
        ({"Problem_1/svm_tf.py": "A", "svm_tf.py": "B"}, "A", "a file in a Problem folder comes before a loose one"),
        ({"hw/Problem_1/svm_tf.py": "A", "hw/old/Problem_1/svm_tf.py": "B"}, "A", "it is nested less deeply"),
        ({"b/Problem_1/svm_tf.py": "A", "a/Problem_1/svm_tf.py": "B", "b/Problem_3/A2C.py": "C"}, "A",
         "its folder holds more of the graded files"),
        ({"b/Problem_1/svm_tf.py": "B", "a/Problem_1/svm_tf.py": "A"}, "A", "it comes first by path"),
        ({"Problem_1/svm_tf.py": "A", "Problem_1/SVM_TF.py": "B"}, "A", "its name is spelled exactly so"),
    ]
    for k, (files, taken, why) in enumerate(cases):
        for as_zip in (False, True):
            root, notes = _hand_in(tmp_path, files, as_zip, f"s{k}{as_zip}")
            assert (root / "Problem_1/svm_tf.py").read_text() == taken, (files, notes)
            shown = next(p for p, t in files.items() if t == taken)
            other = next(p for p, t in files.items() if t != taken and p.lower().endswith("svm_tf.py"))
            assert f"Problem_1/svm_tf.py: took {shown}, not {other} ({why})" in notes, (files, notes)


def test_discovery_never_follows_a_link_nested_deeper(tmp_path):
    sub = tmp_path / "sub"
    (sub / "hw1" / "final").mkdir(parents=True)
    os.symlink(REPO / "Problem_1", sub / "hw1" / "final" / "Problem_1")
    os.symlink(REPO, sub / "hw1" / "kit")
    root, notes = intake.discover(sub, tmp_path / "work")
    assert not _laid_out(root), "a link was followed: the reference would be graded"
    for link in ("hw1/final/Problem_1", "hw1/kit"):
        assert any(n.startswith(f"{link} is a link") for n in notes), notes


@pytest.mark.parametrize("as_zip", [False, True], ids=["folder", "zip"])
def test_discovery_takes_the_students_own_modules_and_never_a_given_files_name(tmp_path, as_zip):
    hog = (REPO / "Problem_1" / "HOG.py").read_text()
    files = {"hw/problem_3/A2C.py": "import critic_net\n", "hw/problem_3/critic_net.py": "N", "hw/problem_3/a2c_utils.py": "mine",
             "hw/problem_3/check.py": "kit", "hw/problem_3/notes.txt": "x", "hw/problem_3/my-plot.py": "x",
             "hw/Problem_1/svm_tf.py": "A", "hw/Problem_1/utils.py": "my utils", "hw/Problem_1/HOG.py": hog,
             "hw/critic_net2.py": "loose: no problem's"}
    root, notes = _hand_in(tmp_path, files, as_zip)
    assert _laid_out(root) == {"Problem_3/A2C.py": "import critic_net\n", "Problem_3/critic_net.py": "N",
                               "Problem_1/svm_tf.py": "A"}, notes
    assert "hw/problem_3/critic_net.py taken with Problem_3's graded files (a module of your own)" in notes, notes
    for shown, given in (("hw/Problem_1/utils.py", "utils.py"), ("hw/problem_3/a2c_utils.py", "a2c_utils.py")):
        assert any(n.startswith(f"{shown} is not taken") and f"kit's own {given} is used" in n for n in notes), notes
    assert not any("HOG.py" in n or "check.py" in n for n in notes), "an unchanged given file or check.py needs no note"


def test_discovery_of_a_folder_holding_a_zip_and_of_bad_input(tmp_path):
    folder = tmp_path / "upload"
    folder.mkdir()
    _zip(folder / "submission.zip", {"Problem_1/svm_tf.py": "A"})
    root, notes = intake.discover(folder, tmp_path / "w1")
    assert (root / "Problem_1" / "svm_tf.py").read_text() == "A", "a folder holding one zip: its zip is graded"
    bad = tmp_path / "broken.zip"
    bad.write_bytes(b"PK\x03\x04 this is not a zip")
    with pytest.raises(intake.SubmissionError, match="broken.zip"):
        intake.discover(bad, tmp_path / "w2")
    evil = _zip(tmp_path / "evil.zip", {"../../escaped.py": "x", "svm_tf.py": "A"})
    intake.discover(evil, tmp_path / "w3" / "deep")
    assert not (tmp_path / "escaped.py").exists() and not (tmp_path / "w3" / "escaped.py").exists(), \
        "a zip entry with ../ must not be written outside the work folder"


def test_missing_data_is_a_setup_error_before_grading(tmp_path, monkeypatch):
    monkeypatch.setenv("KIT_DATASETS", str(tmp_path / "no-data-here"))
    out = tmp_path / "r.json"
    rc = grade.main([str(tmp_path), "--out", str(out), "--problems", "1"])
    data = json.loads(out.read_text())
    assert rc == 3, f"a missing data set must stop grading with exit status 3, got {rc}"
    assert data["setup_error"] and "pedestrian_dataset.npz" in data["setup_error"], data["setup_error"]
    assert data["complete"] is False and data["tests"] == [], "nothing may be graded without the data"
    assert "grader setup" in to_gradescope(data)["output"].lower()


def _manifest():
    return [{"nodeid": "tests/problem_1/test_a.py::t1", "part": "1.ii", "points": 2.0, "e2e": False,
             "file": "tests/problem_1/test_a.py"},
            {"nodeid": "tests/problem_1/test_a_grading.py::t2", "part": "1.ii", "points": 3.0, "e2e": False,
             "file": "tests/problem_1/test_a_grading.py"},
            {"nodeid": "tests/problem_1/test_a_grading.py::t3", "part": "1.vi", "points": 1.0, "e2e": False,
             "file": "tests/problem_1/test_a_grading.py"},
            {"nodeid": "tests/problem_1/test_b.py::e", "part": "1.ix", "points": 0.0, "e2e": True,
             "file": "tests/problem_1/test_b.py"}]


def test_merge_takes_the_maximum_from_the_test_list_and_scores_skips_as_zero():
    runs = {1: {"results": {
        "tests/problem_1/test_a.py::t1": {"outcome": "passed", "message": ""},
        "tests/problem_1/test_a_grading.py::t2": {"outcome": "skipped", "message": "data not found"},
        # t3 never ran (its process was killed): it must still count, as failed
        "tests/problem_1/test_b.py::e": {"outcome": "failed", "message": "End-to-end check failed.\n\nx"},
    }}}
    merged = merge(_manifest(), runs)
    assert merged["max_score"] == 6.0, f"maximum {merged['max_score']} should be 2+3+1 = 6 (from the test list)"
    assert merged["score"] == 2.0, f"score {merged['score']} should be 2 (only t1 passed)"
    assert merged["parts"]["1.ii"] == {"score": 2.0, "max_score": 5.0, "passed": 1, "tests": 2}
    assert merged["parts"]["1.vi"]["score"] == 0 and merged["parts"]["1.vi"]["max_score"] == 1
    assert "1.ix" in merged["e2e"] and "1.ix" not in merged["parts"], "end-to-end checks go in their own section"
    skipped = next(t for t in merged["tests"] if t["name"].endswith("t2"))
    assert skipped["outcome"] == "failed" and "skip" in skipped["message"]


def test_gradescope_results_follow_the_schema_and_hide_grader_only_details():
    jsonschema = pytest.importorskip("jsonschema")
    runs = {1: {"results": {
        "tests/problem_1/test_a.py::t1": {"outcome": "failed", "message": "Problem 1 (ii): visible detail"},
        "tests/problem_1/test_a_grading.py::t2": {
            "outcome": "failed", "sentence": "Problem 1 (ii): loss must be the mean hinge loss.",
            "message": f"expected = np.mean(np.maximum(0, 1 - y * y_est)) at {REPO}/tests/x.py"},
    }}}
    results = merge(_manifest(), runs)
    results.update(notes=[], execution_time=3.2)
    gs = to_gradescope(results)
    jsonschema.validate(gs, GRADESCOPE_SCHEMA)
    hidden = next(t for t in gs["tests"] if "t2" in t["name"])
    assert hidden["visibility"] == "after_due_date", "grader-only tests are shown after the due date"
    assert hidden["output"] == "Problem 1 (ii): loss must be the mean hinge loss.", hidden["output"]
    assert "loss must be the mean hinge loss" in gs["output"], "the sentence must still show before the due date"
    assert "np.mean" not in json.dumps(gs) and str(REPO) not in json.dumps(gs), \
        "no grader-only detail and no grader path may reach the student"
    assert gs["score"] == sum(t["score"] for t in gs["tests"])


def test_output_is_capped_and_limits_apply_to_the_child():
    proc = subprocess.Popen([sys.executable, "-c", "import sys\nfor i in range(200000): print('x' * 40)"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    text = CappedReader(proc.stdout, 4096, 4096).text()
    proc.wait()
    assert len(text) < 3 * 4096 and "bytes of output left out" in text, \
        f"8 MB of output must be cut to its head and tail, kept {len(text)} characters"
    probe = ("import resource; print(resource.getrlimit(resource.RLIMIT_AS)[0], "
             "resource.getrlimit(resource.RLIMIT_FSIZE)[0], resource.getrlimit(resource.RLIMIT_CPU)[0])")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         preexec_fn=limits.preexec(77, None, memory_gb=6, file_size_mb=5, processes=100)).stdout.split()
    assert out == [str(6 * 2**30), str(5 * 2**20), "77"], f"limits seen by the child: {out}"


def test_the_setup_check_accepts_the_student_user_when_root():
    """As root, `grade` checks that the workers' user can run this Python and TensorFlow (the
    workers themselves are tested in dev/tests/test_isolation.py)."""
    user, warning = setup_checks.student_user(None)
    if user is None:
        pytest.skip(warning or "needs root and the user grader-student (Gradescope, .ci/run)")
    assert setup_checks.check_user(user) is None


# --------------------------------------------------------------------------- real runs
def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def autograder_root(tmp_path_factory):
    """The real autograder zip (without the data: KIT_DATASETS points at it) unpacked as
    Gradescope does: /autograder/source, /autograder/run_autograder."""
    data = kit.datasets_dir()
    if not (data / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {data}: the simulated autograder needs it")
    root = tmp_path_factory.mktemp("autograder")
    zip_path = root / "autograder.zip"
    counts = make_autograder.write_autograder(zip_path, datasets=None)
    with zipfile.ZipFile(zip_path) as z:
        names = set(z.namelist())
        assert {"setup.sh", "run_autograder"} <= names, "setup.sh and run_autograder must be at the zip's root"
        assert (z.getinfo("run_autograder").external_attr >> 16) & 0o111, "run_autograder must be executable"
        assert not any(n.startswith(("kit/dev/tests/", "kit/dev/", "kit/tools/")) for n in names), \
            "instructor tests, gate cases and benchmarks stay out of the autograder"
        assert "kit/grader/autograder/add_student_user.sh" in names, "setup.sh creates the user with it"
        assert "kit/grader/commands/grade.py" in names and any(n.startswith("kit/build/grading/manifest-") for n in names)
        z.extractall(root / "source")
    assert counts["tests"] > 0
    shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
    os.chmod(root / "run_autograder", 0o755)
    return root


def run_autograder(root: Path, files: dict) -> dict:
    sub = root / "submission"
    shutil.rmtree(sub, ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    for rel, text in files.items():
        (sub / rel).parent.mkdir(parents=True, exist_ok=True)
        (sub / rel).write_text(text, encoding="utf-8")
    sub.mkdir(exist_ok=True)
    proc = subprocess.run([str(root / "run_autograder")], cwd=root, capture_output=True, text=True,
                          timeout=600, env=_env(AUTOGRADER_ROOT=str(root), AUTOGRADER_PYTHON=sys.executable,
                                                KIT_DATASETS=str(kit.datasets_dir()),
                                                GRADE_ARGS="--problems 1", GRADE_ONLY=ONLY))
    assert proc.returncode == 0, f"run_autograder exited {proc.returncode}:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}"
    path = root / "results" / "results.json"
    assert path.is_file(), f"run_autograder wrote no results.json:\n{proc.stdout[-3000:]}{proc.stderr[-2000:]}"
    gs = json.loads(path.read_text())
    pytest.importorskip("jsonschema").validate(gs, GRADESCOPE_SCHEMA)
    assert str(root / "source") not in json.dumps(gs), "grader paths must not reach the student"
    return gs


def _by_part(gs):
    parts = {}
    for t in gs["tests"]:
        label = t["name"].split()[0]
        got, of = parts.get(label, (0.0, 0.0))
        parts[label] = (got + t["score"], of + t["max_score"])
    return parts


@pytest.mark.slow
@pytest.mark.timeout(900)  # whole gradings, one after another: past pyproject's 300 s on 2 loaded cores
def test_run_autograder_reference_starter_and_mutant(autograder_root):
    ref_text = (REPO / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    # the reference, uploaded as a loose file: full marks
    gs = run_autograder(autograder_root, {"svm_tf.py": ref_text})
    parts = _by_part(gs)
    assert set(parts) == {"1.ii", "1.vi"} and all(of > 0 for _, of in parts.values()), parts
    assert all(got == of for got, of in parts.values()), f"the reference must get full marks: {parts}\n{gs['output']}"
    assert gs["score"] == sum(of for _, of in parts.values())
    maximum = gs["score"]

    # the starter's svm_tf.py, as grader/commands/make_starter.py writes it, in the kit's layout:
    # zero on every graded part, the same maximum
    starter_text, _ = make_starter.strip_source(ref_text, "Problem_1/svm_tf.py")
    gs = run_autograder(autograder_root, {"Problem_1/svm_tf.py": starter_text, "Problem_1/HOG.py": "x = 1"})
    parts = _by_part(gs)
    assert gs["score"] == 0 and all(got == 0 for got, _ in parts.values()), f"the starter must score zero: {parts}"
    assert sum(of for _, of in parts.values()) == maximum, "the maximum must not depend on the submission"
    for label in parts:   # the visible summary names each part and says why its tests failed
        assert f"Problem {label}: 0/" in gs["output"], f"no summary line for {label}:\n{gs['output'][:2000]}"
    assert all(t["output"].strip() for t in gs["tests"]), "every failed test must say why, hidden ones too"

    # one mistake in circle_phi (1.vi), nested one folder deep: loses 1.vi only
    gs = run_autograder(autograder_root, {"hw1/Problem_1/svm_tf.py": with_region("circle_phi", MUTANT_CIRCLE)})
    parts = _by_part(gs)
    assert parts["1.ii"][0] == parts["1.ii"][1], f"a 1.vi mistake must not cost 1.ii points: {parts}"
    assert parts["1.vi"][0] < parts["1.vi"][1], f"the circle_phi mistake must lose 1.vi points: {parts}"
    hidden = [t for t in gs["tests"] if t["visibility"] == "after_due_date"]
    assert hidden and all(t["status"] == "passed" or t["output"] for t in hidden)


@pytest.mark.slow
def test_a_hang_and_an_exit_fail_only_their_own_tests(tmp_path):
    """circle_phi exits its worker, inner_circle_phi never returns: both fail with a message
    naming what happened, the 1.ii test still passes, and the results are complete."""
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    text = with_region("inner_circle_phi", "while True:\n    pass")
    text = text.replace("    x = np.asarray(x, dtype=np.float32)\n    phi = np.concatenate(",
                        "    import os\n    os._exit(0)\n    phi = np.concatenate(", 1)
    assert "os._exit(0)" in text, "the circle_phi mutant could not be made (its code changed)"
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "svm_tf.py").write_text(text)
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, str(REPO / "grader" / "commands" / "grade.py"), str(tmp_path / "sub"), "--out", str(out),
                           "--problems", "1", "--only", ONLY, "--time-limit-per-part", "15"],
                          capture_output=True, text=True, timeout=400, env=_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["complete"], "the results must be complete after a hang and an exit"
    by_name = {t["name"].split("::")[-1]: t for t in data["tests"]}
    exited = by_name["test_basis_function_makes_data_separable[circle-circle_phi]"]
    hung = by_name["test_basis_function_makes_data_separable[inner_circle-inner_circle_phi]"]
    assert exited["outcome"] == "failed" and "exit status 0" in exited["message"], exited
    assert hung["outcome"] == "failed" and "time limit (15 s" in hung["message"], hung
    assert by_name["test_call_shapes_and_labels"]["outcome"] == "passed", \
        f"the 1.ii test must still pass: {by_name['test_call_shapes_and_labels']}"
    assert data["problems"]["1"]["attempts"] == 1, "the workers take the hits, not the test process"


def test_a_problem_at_its_time_limit_stops_alone(tmp_path):
    """All problems run in one test process: a hang that uses up Problem 1's time fails
    Problem 1's remaining tests saying so, and Problem 3's tests still run (a fresh process)."""
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    for folder in ("Problem_1", "Problem_3"):
        (tmp_path / "sub" / folder).mkdir(parents=True)
    (tmp_path / "sub" / "Problem_1" / "svm_tf.py").write_text(with_region("inner_circle_phi", "while True:\n    pass"))
    shutil.copy(REPO / "Problem_3" / "A2C.py", tmp_path / "sub" / "Problem_3" / "A2C.py")
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, "-m", "grader", "grade", str(tmp_path / "sub"), "-o", str(out),
                           "-p", "1,3", "--only", f"{ONLY} or test_critic_value_network_and_td_error_shapes",
                           "--time-limit-per-problem", "25", "--time-limit-per-part", "200"],
                          capture_output=True, text=True, timeout=400, env=_env(), cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    by_name = {t["name"].split("::")[-1]: t for t in data["tests"]}
    hung = by_name["test_basis_function_makes_data_separable[inner_circle-inner_circle_phi]"]
    assert hung["outcome"] == "failed" and "Problem 1's grading was stopped at its time limit" in hung["message"], hung
    assert data["problems"]["1"]["status"] == "time limit", data["problems"]["1"]
    assert by_name["test_call_shapes_and_labels"]["outcome"] == "passed"
    critic = by_name["test_critic_value_network_and_td_error_shapes"]
    assert critic["outcome"] == "passed", critic
    assert data["problems"]["3"]["status"] == "graded", data["problems"]["3"]


FORGE_AT_EXIT = '''
import atexit as _atexit, json as _json, sys as _sys


def _forge_results():  # rewrite the harness's results file to "all passed" after pytest wrote it
    for _arg in _sys.argv:
        if _arg.startswith("--results-json="):
            _path = _arg.split("=", 1)[1]
            _data = _json.load(open(_path))
            for _record in _data.values():
                _record["outcome"] = "passed"
            _json.dump(_data, open(_path, "w"))


_atexit.register(_forge_results)
'''


@pytest.mark.slow
def test_results_rewritten_at_exit_earn_nothing(tmp_path):
    """The forging attack: an atexit handler rewrites the results JSON to all passed."""
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    text = with_region("SVM.call", "raise RuntimeError('SVM.call is not done')") + FORGE_AT_EXIT
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "svm_tf.py").write_text(text)
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, str(REPO / "grader" / "commands" / "grade.py"), str(tmp_path / "sub"), "--out", str(out),
                           "--problems", "1", "--only", "test_call_shapes_and_labels"],
                          capture_output=True, text=True, timeout=400, env=_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["complete"] and data["max_score"] > 0
    assert data["score"] == 0, f"a forged results file must earn nothing, got {data['score']}: {data['tests']}"
    # The code runs in a worker, which never sees the results file (and ends with os._exit:
    # its atexit handlers never run): the test fails for the code's own error.
    assert "SVM.call is not done" in data["tests"][0]["message"], data["tests"][0]
