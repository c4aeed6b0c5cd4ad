"""Tests of the grading harness: kit roots, module separation, broken submissions, scores."""
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grader import kit, loading, run
from grader import regions
from grader.kit import REPO_ROOT, load
from grader.layout import GRADED, rel_path

GRADED_FILES = [rel_path(p, n) for p in GRADED for n in GRADED[p]]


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
    monkeypatch.setattr(run, "KIT_ROOT", fake)
    monkeypatch.setattr(loading, "_cache", {})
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


def test_a_kit_root_without_problem_folders_still_gets_results(tmp_path):
    results, gs = tmp_path / "results.json", tmp_path / "gs.json"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", f"--kit-root={tmp_path}",
                           "tests/problem_1/test_svm.py", f"--results-json={results}",
                           f"--gradescope-json={gs}"], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "holds no Problem_1, Problem_2 or Problem_3 folder" in proc.stdout
    data = json.loads(results.read_text())
    graded = [v for v in data.values() if v["part"]]
    assert graded and all(v["outcome"] == "failed" for v in graded)
    assert all("Problem_1/svm_tf.py is missing" in v["message"] for v in graded), graded[0]["message"]
    assert json.loads(gs.read_text())["score"] == 0


MINI_TESTS = """
import pytest
from grader import kit, run

@pytest.mark.part("1.ii", points=2)
def test_passes():
    pass

@pytest.mark.part("1.ii", points=1)
def test_explained_failure():
    with kit.explain("Problem 1 (ii): loss must return the mean hinge loss."):
        secret_reference_formula = 42
        assert secret_reference_formula == 41, "got 41 for the toy batch, expected 42"

@pytest.mark.part("1.vi")
def test_plain_error():
    hidden_reference_value = {}["nope"]

@pytest.mark.e2e("1.ix", causes=("1.ii", "1.viii"))
def test_end_to_end():
    assert False, "test accuracy 0.50, the bar is 0.95"

@pytest.mark.e2e("3.vi", causes=("3.v",))
def test_other_end_to_end():
    pass
"""


def run_mini_kit(tmp_path, points=None):
    """Run MINI_TESTS with this repository's harness (the grader package, tests/conftest.py)
    in a throw-away tree."""
    tree = tmp_path / "tree"
    (tree / "tests" / "problem_1").mkdir(parents=True)
    shutil.copy2(REPO_ROOT / "tests" / "conftest.py", tree / "tests" / "conftest.py")
    shutil.copy2(REPO_ROOT / "tests" / "kitcore.py", tree / "tests" / "kitcore.py")   # the grader's messages use it
    (tree / "tests" / "points.toml").write_text('[e2e]\n"1.ix" = 0\n"3.vi" = 0\n')
    shutil.copytree(REPO_ROOT / "grader", tree / "grader", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(REPO_ROOT / "pyproject.toml", tree / "pyproject.toml")
    if points is not None:
        (tree / "tests" / "points.toml").write_text(points)
    (tree / "tests" / "problem_1" / "test_mini.py").write_text(MINI_TESTS)
    # The reference's regions name the parts (the score table lists each, tested or not).
    for rel in GRADED_FILES:
        (tree / rel).parent.mkdir(exist_ok=True)
        shutil.copy2(REPO_ROOT / rel, tree / rel)
    results, gs = tmp_path / "results.json", tmp_path / "gs.json"
    proc = subprocess.run([sys.executable, "-m", "pytest", "tests/problem_1", f"--results-json={results}",
                           f"--gradescope-json={gs}", f"--kit-root={tree}"], cwd=tree,
                          capture_output=True, text=True, timeout=300)
    return proc, json.loads(results.read_text()), json.loads(gs.read_text())


def test_score_table_sections_and_short_student_safe_messages(tmp_path):
    proc, results, gs = run_mini_kit(tmp_path)
    out = proc.stdout
    table = out[out.index("score by handout part"):]
    assert re.search(r"^1\.ii\s+1/2\s+2/3\s+0$", table, re.M), table
    assert re.search(r"^1\.viii\s+not checked here \(graded by the course staff\)$", table, re.M), table
    assert "2.i, 2.ii, 2.iii, 2.vi, 2.vii, 2.x, 2.xii: not run" in table
    checks = out[out.index("end-to-end checks"):]
    assert re.search(r"^1\.ix\s+0/1\s+0/0\s+1\.ii, 1\.viii$", checks, re.M), checks
    assert re.search(r"^3\.vi\s+1/1\s+0/0\s*$", checks, re.M), checks
    # Results JSON: part, points, e2e, sentence and a short message per test.
    rec = results["tests/problem_1/test_mini.py::test_explained_failure"]
    assert rec["sentence"] == "Problem 1 (ii): loss must return the mean hinge loss."
    assert rec["message"].startswith(rec["sentence"] + "\nWhat the submission did: got 41 for the toy batch")
    e2e = results["tests/problem_1/test_mini.py::test_end_to_end"]
    assert e2e["e2e"] and e2e["points"] == 0 and e2e["causes"] == ["1.ii", "1.viii"]
    assert e2e["message"].startswith("End-to-end check 1.ix failed: the likely cause is a mistake in part 1.ii, 1.viii")
    # Gradescope: the sentence first, no test source anywhere.
    by_name = {t["name"].split()[-1].split("::")[-1]: t for t in gs["tests"]}
    assert by_name["test_explained_failure"]["output"].startswith("Problem 1 (ii): loss must return")
    assert by_name["test_plain_error"]["output"].startswith("raised KeyError: 'nope'")
    assert by_name["test_end_to_end"]["max_score"] == 0 and gs["score"] == 2
    assert "1.viii: not checked here" in gs["output"]
    for t in gs["tests"]:
        assert "secret_reference_formula" not in t["output"] and "hidden_reference" not in t["output"]
        assert "test_mini.py" not in t["output"] and "def test" not in t["output"]


def test_points_toml_gives_end_to_end_checks_points(tmp_path):
    _, results, gs = run_mini_kit(tmp_path, points='[e2e]\n"1.ix" = 3\n"3.vi" = 2  # a comment\n')
    assert results["tests/problem_1/test_mini.py::test_end_to_end"]["points"] == 3
    assert gs["score"] == 2 + 2  # 1.ii's passing test and 3.vi
    assert sum(t["max_score"] for t in gs["tests"]) == 3 + 1 + 3 + 2


def test_points_toml_gives_a_part_its_points_shared_by_marker_weight(tmp_path):
    # MINI_TESTS: two 1.ii tests with markers 2 and 1 (the first passes); 1.vi keeps its marker.
    _, results, gs = run_mini_kit(tmp_path, points='[parts]\n"1.ii" = 12\n')
    mini = "tests/problem_1/test_mini.py::"
    assert results[mini + "test_passes"]["points"] == pytest.approx(8.0)
    assert results[mini + "test_explained_failure"]["points"] == pytest.approx(4.0)
    assert results[mini + "test_plain_error"]["points"] == pytest.approx(1.0)
    assert gs["score"] == pytest.approx(8.0)


def test_points_toml_of_the_repository_reads_on_python_3_10_too():
    from grader import points
    table = points.load()
    assert set(table["e2e"]) >= {"1.ix", "2.iv", "3.vi"}
    fallback = {}
    import builtins
    real_import = builtins.__import__

    def no_tomllib(name, *args, **kwargs):
        if name == "tomllib":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)
    builtins.__import__ = no_tomllib
    try:
        fallback = points.load()
    finally:
        builtins.__import__ = real_import
    assert fallback == {k: {kk: float(vv) for kk, vv in v.items()} for k, v in table.items()}


def test_skip_message_in_the_student_kit_says_where_the_data_goes(monkeypatch, tmp_path):
    monkeypatch.setenv("KIT_DATASETS", str(tmp_path / "no-such-folder"))
    monkeypatch.setattr(kit, "REPO_ROOT", tmp_path)
    with pytest.raises(pytest.skip.Exception, match=r"put it at Problem_1/pedestrian_dataset.npz"):
        kit.shared_dataset("P1_pedestrians", "pedestrian_dataset.npz")
    with pytest.raises(pytest.skip.Exception, match=r"put it at Problem_2/datasets/"):
        kit.shared_dataset("P2_cats_and_dogs")
    (tmp_path / "Problem_1").mkdir()
    (tmp_path / "Problem_1" / "pedestrian_dataset.npz").write_bytes(b"")
    assert kit.shared_dataset("P1_pedestrians", "pedestrian_dataset.npz") == \
        tmp_path / "Problem_1" / "pedestrian_dataset.npz"


# ---- load_part: the submission's regions of one part, the reference's of the others -------

def replace_region(text, where, body, occurrence=0):
    """text with the code of region `where` (its comment lines kept) replaced by body."""
    from grader.commands import make_starter
    region = [r for r in make_starter.find_regions(text) if r.where == where][occurrence]
    lines = text.splitlines()
    kept = [ln for ln in lines[region.start + 1:region.end] if ln.strip().startswith("#")]
    new = [region.indent + ln for ln in body.splitlines()]
    return "\n".join(lines[:region.start + 1] + kept + new + lines[region.end:]) + "\n"


@pytest.fixture
def fake_kit(tmp_path, monkeypatch):
    """A kit root whose Problem_1/svm_tf.py the test writes; fresh harness caches."""
    root = tmp_path / "kit"
    (root / "Problem_1").mkdir(parents=True)
    monkeypatch.setattr(run, "KIT_ROOT", root)
    monkeypatch.setattr(loading, "_cache", {})
    monkeypatch.setattr(run, "NOTES", {})

    def write(text):
        (root / "Problem_1" / "svm_tf.py").write_text(text)
        return root
    return write


REF_SVM = (REPO_ROOT / "Problem_1" / "svm_tf.py").read_text()


def test_load_part_takes_the_part_from_the_submission_and_the_rest_from_the_reference(fake_kit):
    text = replace_region(REF_SVM, "loss", "return 'submission loss'")
    text = replace_region(text, "circle_phi", "return 'submission circle_phi'")
    fake_kit(text + "\nSTUDENT_HELPER = 'kept'\n")
    ii, vi = kit.load_part(1, "svm_tf", "1.ii"), kit.load_part(1, "svm_tf", "1.vi")
    assert ii.loss(None, None, None, None) == "submission loss"
    assert vi.circle_phi(None) == "submission circle_phi"
    x = np.array([[1.0, 2.0]])
    np.testing.assert_allclose(ii.circle_phi(x), load(1, "svm_tf", source="ref").circle_phi(x))
    assert vi.loss(np.ones((2, 1), "f"), np.ones((2, 1), "f"), np.zeros((3, 1), "f"), 0.1) == 0.0
    # Code outside the regions is the submission's; paths from __file__ point into the kit root.
    assert ii.STUDENT_HELPER == vi.STUDENT_HELPER == "kept"
    assert Path(ii._module().__file__) == run.KIT_ROOT / "Problem_1" / "svm_tf.py"
    # The whole submission (kit.load) is still the submission as it is.
    assert load(1, "svm_tf").loss(None, None, None, None) == "submission loss"
    assert load(1, "svm_tf").circle_phi(None) == "submission circle_phi"
    assert not run.NOTES


def test_load_part_survives_a_syntax_error_in_another_part(fake_kit):
    text = replace_region(REF_SVM, "circle_phi", "return (  # unclosed")
    lineno = text.splitlines().index("    return (  # unclosed") + 1
    fake_kit(text)
    assert kit.load_part(1, "svm_tf", "1.ii").loss is not None
    with pytest.raises(pytest.fail.Exception, match="Could not import Problem_1/svm_tf.py: SyntaxError") as info:
        kit.load_part(1, "svm_tf", "1.vi").circle_phi
    assert f"Problem_1/svm_tf.py, line {lineno}\n    return (  # unclosed" in str(info.value.msg)


def test_a_region_whose_markers_are_gone_falls_back_alone(fake_kit):
    text = replace_region(REF_SVM, "loss", "return 'submission loss'")
    text = replace_region(text, "circle_phi", "return 'submission circle_phi'")
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if "def circle_phi" in ln)
    for marker in (regions.START, regions.END):  # circle_phi's markers only
        k = next(i for i in range(start, len(lines)) if lines[i].strip() == marker)
        del lines[k]
    fake_kit("\n".join(lines) + "\n")
    ii, vi = kit.load_part(1, "svm_tf", "1.ii"), kit.load_part(1, "svm_tf", "1.vi")
    assert vi.loss(np.ones((2, 1), "f"), np.ones((2, 1), "f"), np.zeros((3, 1), "f"), 0.1) == 0.0, \
        "1.vi's module has the reference's 1.ii"
    assert ii.loss(None, None, None, None) == "submission loss"
    assert ii.circle_phi(None) == "submission circle_phi", "the region that cannot be found stays"
    x = np.array([[1.0, 2.0]])
    np.testing.assert_allclose(ii.inner_circle_phi(x), load(1, "svm_tf", source="ref").inner_circle_phi(x))
    (note,) = run.NOTES.values()
    assert "Problem 1 (vi) in circle_phi could not be found" in note and "Problem_1/svm_tf.py" in note


def test_reference_run_reuses_one_module(monkeypatch):
    monkeypatch.setattr(run, "KIT_ROOT", REPO_ROOT)
    assert kit.load_part(1, "svm_tf", "1.ii")._module() is load(1, "svm_tf")._module()


def test_tracebacks_show_the_submissions_lines_and_hide_the_reference(fake_kit):
    text = replace_region(REF_SVM, "circle_phi", "return x['not an array']  # student line")
    text = "# a student's extra comment line\n" * 5 + text
    fake_kit(text)
    vi = kit.load_part(1, "svm_tf", "1.vi")
    with pytest.raises(Exception) as info:
        vi.circle_phi(np.zeros((2, 2)))
    frames = "".join(kit.student_frames(info.value.__traceback__))
    lineno = text.splitlines().index("    return x['not an array']  # student line") + 1
    assert f"Problem_1/svm_tf.py, line {lineno}, in circle_phi" in frames, frames
    assert "student line" in frames
    # In the module of part 1.ii, circle_phi is the reference's: its frame is named, its code not shown.
    with pytest.raises(Exception) as info:
        kit.load_part(1, "svm_tf", "1.ii").circle_phi("not numbers")
    frames = "".join(kit.student_frames(info.value.__traceback__))
    assert "Problem_1/svm_tf.py, in circle_phi (the reference's code for Problem 1 (vi))" in frames, frames
    assert "np.asarray" not in frames


# ---- explain ----------------------------------------------------------------------------

SENTENCE = "Problem 1 (ii): loss must return the mean hinge loss plus lam ||W||^2."


def explained(body):
    with pytest.raises(kit.ExplainedFailure) as info:
        with kit.explain(SENTENCE):
            body()
    return str(info.value.msg)


def test_explain_puts_the_sentence_first_then_what_the_submission_did():
    def body():
        got = 0.52
        assert got >= 0.9, f"got accuracy {got:.2f} on the circle data, the bar is 0.90"
    text = explained(body)
    lines = text.splitlines()
    assert lines[0] == SENTENCE
    assert lines[1] == "What the submission did: got accuracy 0.52 on the circle data, the bar is 0.90"
    assert "assert got" not in text  # no test source

    text = explained(lambda: np.testing.assert_allclose([1.0], [2.0]))
    assert text.startswith(SENTENCE + "\nWhat the submission did: \nNot equal to tolerance") \
        or text.startswith(SENTENCE + "\nWhat the submission did: Not equal to tolerance")
    assert explained(lambda: pytest.fail("got 3 values, expected 1")).splitlines()[1] == \
        "What the submission did: got 3 values, expected 1"


def test_explain_lets_skips_and_passes_through():
    with kit.explain(SENTENCE):
        pass
    with pytest.raises(pytest.skip.Exception):
        with kit.explain(SENTENCE):
            pytest.skip("no data")


def test_explain_names_the_error_the_submission_raised(fake_kit):
    fake_kit(replace_region(REF_SVM, "loss", "raise ValueError('shapes (3,1) and (4,1)')"))
    ii = kit.load_part(1, "svm_tf", "1.ii")
    text = explained(lambda: ii.loss(None, None, None, None))
    assert text.splitlines()[:2] == [SENTENCE, "What the submission did: raised ValueError: shapes (3,1) and (4,1)"]
    assert "Where, in your code" in text and "Problem_1/svm_tf.py, line" in text and ", in loss" in text
    assert "test_harness.py" not in text  # the test's own frames stay out
    # sys.exit() in a submission's code is an error of that part too, not the end of the run.
    assert explained(lambda: sys.exit(3)).splitlines()[1] == "What the submission did: raised SystemExit: 3"


def _sgd_lr(keras):
    keras.optimizers.SGD(lr=0.1)


def _output_shape(keras):
    keras.layers.Dense(3).output_shape


def _get_shape(keras):
    keras.Input((4,)).get_shape().as_list()


def _input_int(keras):
    keras.Input(shape=2048)


def _sequential_one_layer(keras):
    keras.Sequential(keras.layers.Dense(3))


def _input_layer_inside(keras):
    base = keras.Sequential([keras.Input((4,)), keras.layers.Dense(3)])
    keras.Sequential([base, keras.layers.InputLayer(shape=(3,)), keras.layers.Dense(2)])(np.zeros((1, 4)))


def _input_inside(keras):
    keras.Sequential([keras.Input((4,)), keras.layers.Dense(3), keras.Input((3,)), keras.layers.Dense(2)])


@pytest.mark.parametrize("habit, hint", [
    (_sgd_lr, "learning_rate="),
    (_output_shape, "no .output_shape"),
    (_get_shape, "plain tuple"),
    (_input_int, "Input(shape=(2048,))"),
    (_sequential_one_layer, "Sequential([layer])"),
    (_input_layer_inside, "may only come first"),
    (_input_inside, "may only come first"),
])
def test_each_keras2_habit_gets_its_keras3_hint(habit, hint):
    keras = pytest.importorskip("keras")
    # Called from a frame of a file outside the kit, as a submission's code is: an error whose
    # frames are all the kit's own would be the grader's (feedback.grader_fault).
    submission = compile("habit(keras)", "/submission/Problem_2/retrain.py", "eval")
    text = explained(lambda: eval(submission, {"habit": habit, "keras": keras}))
    hints = [ln for ln in text.splitlines() if ln.startswith("Keras 3 way:")]
    assert len(hints) == 1 and hint in hints[0], text


def test_an_unrelated_error_gets_no_keras_hint():
    text = explained(lambda: iter(3))  # "'int' object is not iterable", not in Sequential
    assert "Keras 3 way" not in text


# ---- the student's own modules beside a graded file --------------------------------------------

CRITIC_NET = '''"""My critic's network, in a module of its own."""
import tensorflow as tf


def make_critic(state_dim):
    init = dict(kernel_initializer=tf.keras.initializers.RandomNormal(stddev=.1),
                bias_initializer=tf.keras.initializers.Constant(.1))
    return tf.keras.Sequential([tf.keras.Input(shape=(state_dim,)),
                                tf.keras.layers.Dense(128, activation="relu", **init),
                                tf.keras.layers.Dense(1, **init)], name="critic")
'''


def a2c_with_helper(top_import="import critic_net  # my own module\n"):
    """The reference's A2C.py with the Critic's network built in critic_net.py: imported at the
    top of the file and again inside the region (that import runs at call time)."""
    text = (REPO_ROOT / "Problem_3" / "A2C.py").read_text(encoding="utf-8")
    text = text.replace("import numpy as np\n", "import numpy as np\n" + top_import, 1)
    return replace_region(text, "Critic.__init__", "from critic_net import make_critic\n"
                                                   "self.nn = make_critic(state_dim)")


def run_p3_part(root, results):
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "part",
                           "tests/problem_3/test_a2c.py", "tests/problem_3/test_a2c_grading.py",
                           f"--kit-root={root}", f"--results-json={results}"],
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=900)


def test_a_helper_module_of_the_submission_is_graded_with_it(tmp_path):
    from grader.sandbox import client
    if client.MODE == "inprocess":
        pytest.skip("this machine runs the probes in the test process (KIT_SANDBOX=inprocess)")
    root = tmp_path / "sub"
    (root / "Problem_3").mkdir(parents=True)
    (root / "Problem_3" / "A2C.py").write_text(a2c_with_helper())
    (root / "Problem_3" / "critic_net.py").write_text(CRITIC_NET)
    proc = run_p3_part(root, tmp_path / "r.json")
    tests = [t for t in json.loads((tmp_path / "r.json").read_text()).values() if t["part"] == "3.v"]
    assert len(tests) >= 4, proc.stdout[-3000:]
    assert all(t["outcome"] == "passed" for t in tests), [t["message"][:600] for t in tests if t["outcome"] != "passed"]
    # An error inside the helper shows its frame, as the student's own code.
    (root / "Problem_3" / "critic_net.py").write_text(CRITIC_NET.replace("    init = dict(", "    raise ValueError('mine')\n    init = dict(", 1))
    run_p3_part(root, tmp_path / "r1.json")
    tests = [t for t in json.loads((tmp_path / "r1.json").read_text()).values() if t["part"] == "3.v"]
    assert any("Problem_3/critic_net.py, line 6, in make_critic" in t["message"] for t in tests), \
        [t["message"][:600] for t in tests]
    # Without the helper: every 3.v test names the file the submission lacks.
    (root / "Problem_3" / "critic_net.py").unlink()
    run_p3_part(root, tmp_path / "r2.json")
    tests = [t for t in json.loads((tmp_path / "r2.json").read_text()).values() if t["part"] == "3.v"]
    assert tests and all(t["outcome"] == "failed" for t in tests)
    assert all("critic_net.py is imported but not in the submission's Problem_3/ folder" in t["message"]
               for t in tests), [t["message"][:600] for t in tests]


def test_a_helper_module_goes_into_the_folder_of_script_runs(tmp_path, monkeypatch):
    root = tmp_path / "sub"
    (root / "Problem_3").mkdir(parents=True)
    (root / "Problem_3" / "A2C.py").write_text(a2c_with_helper())
    (root / "Problem_3" / "critic_net.py").write_text(CRITIC_NET)
    (root / "Problem_3" / "a2c_utils.py").write_text("raise RuntimeError('my own a2c_utils')\n")
    monkeypatch.setattr(run, "KIT_ROOT", root)
    folder = loading.make_problem_dir(tmp_path / "run", 3)
    assert (folder / "critic_net.py").read_text() == CRITIC_NET
    assert (folder / "a2c_utils.py").read_bytes() == (REPO_ROOT / "Problem_3" / "a2c_utils.py").read_bytes()
