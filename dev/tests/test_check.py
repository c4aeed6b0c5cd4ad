"""check.py, the students' self-check: per part, in-process, from the kit root and from each
Problem folder; every part fails naming itself on the starter and passes on the reference."""
import os
import re
import subprocess
import sys

import pytest

from grader import layout
from grader.kit import REPO_ROOT

# The parts whose self-checks ship (tests/problem_N/test_*.py carry their part markers).
CHECKED = sorted({m for p in (REPO_ROOT / "tests").glob("problem_*/test_*.py") if not p.name.endswith("_grading.py")
                  for m in re.findall(r"""mark\.(?:part|e2e)\(\s*["'](\d\.[ivxlc]+)["']""", p.read_text())},
                 key=layout.part_key)


# The student's shell: none of this run's pytest options (PYTEST_ADDOPTS=-v would change the output).
ENV = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}


def check(cwd, *args, timeout=900, tmp=None):
    env = dict(ENV, TMPDIR=str(tmp)) if tmp else ENV
    proc = subprocess.run([sys.executable, "check.py", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


def verdicts(out: str) -> dict:
    """{'1.ii': 'passed' | 'FAILED' | 'skipped'} from the summary's lines."""
    return {f"{p}.{r}": v for v, p, r in re.findall(r"^(passed|FAILED|skipped) +Problem (\d) \(([ivxlc]+)\)",
                                                     out, re.M)}


def test_every_shipped_check_names_a_code_part():
    assert CHECKED and set(CHECKED) <= set(layout.CODE_PARTS) | {"1.ix", "2.iv", "3.vi"}


@pytest.mark.slow
def test_reference_passes_every_part(tmp_path):
    code, out = check(REPO_ROOT, tmp=tmp_path)
    assert code == 0, out[-3000:]
    assert verdicts(out) == {p: "passed" for p in CHECKED}, out[-3000:]
    assert "points" not in out.lower()
    left = [p.name for p in tmp_path.iterdir() if p.name.startswith("check-")]
    assert not left, f"the self-check left its folders in the temp folder: {left}"


@pytest.mark.slow
def test_starter_fails_every_part_naming_it_from_the_root(starter):
    code, out = check(starter)
    assert code == 1, out[-3000:]
    assert verdicts(out) == {p: "FAILED" for p in CHECKED}, out[-3000:]
    for p in CHECKED:
        problem, roman = p.split(".")
        block = out.split(f"FAILED  Problem {problem} ({roman})", 1)[1].split("\nFAILED", 1)[0]
        assert re.search(rf"implement \w|Problem {problem} \({roman}\)", block), block[:1000]
    assert "no self-check for" not in out  # every part that asks for code has its checks


@pytest.mark.parametrize("problem", [1, 2, 3])
def test_starter_problem_folder_checks_one_part(starter, problem):
    part = next(p for p in CHECKED if p.startswith(f"{problem}."))
    code, out = check(starter / f"Problem_{problem}", part.split(".")[1])
    assert code == 1 and verdicts(out) == {part: "FAILED"}, out[-3000:]
    assert f"implement " in out and "Traceback" not in out


def test_every_failing_check_of_a_part_is_explained_in_full(starter):
    code, out = check(starter / "Problem_2", "vii")
    assert code == 1 and verdicts(out) == {"2.vii": "FAILED"}, out[-3000:]
    assert "(1) of 3:" in out and "(3) of 3:" in out and "also:" not in out, out[-3000:]
    assert out.count("What your code did: raised NotImplementedError") == 3, out[-3000:]


def test_unknown_part_and_missing_packages_say_so(starter, tmp_path):
    code, out = check(starter, "9")
    assert code == 2 and "parts look like 1.ii" in out
    # A part that asks for no code: what to do instead, and no error.
    code, out = check(starter, "1.iv")
    assert code == 0 and "Problem 1 (iv) asks for no code" in out and "1.ii, 1.vi, 1.viii" in out, out[-3000:]
    code, out = check(starter / "Problem_2", "iv")
    assert code == 0 and "Problem 2 (iv) asks for no code" in out and "2.xii" in out and "1.ii" not in out, out[-3000:]
    # A Python without the kit's packages (the system one, say): one line, not a traceback.
    proc = subprocess.run([sys.executable, "-I", "-S", "check.py", "1.ii"], cwd=starter, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "pip install -r requirements.txt" in proc.stdout, proc.stdout + proc.stderr


def test_pytest_inside_a_problem_folder_runs_that_problems_checks(starter):
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q"], cwd=starter / "Problem_1", env=ENV,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "test_svm.py::" in proc.stdout and "problem_2" not in proc.stdout


@pytest.fixture(scope="module")
def student_kit():
    """tests/kit.py, the self-check's own kit (the grader's plugin puts grader.kit in `kit`'s place)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("student_kit", REPO_ROOT / "tests" / "kit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("habit, hint", [
    (lambda keras: keras.optimizers.SGD(lr=0.01), "learning_rate="),
    (lambda keras: keras.Input(shape=2048), "Input(shape=(2048,))"),
    (lambda keras: keras.Sequential(keras.layers.Dense(3)), "Sequential([layer])"),
])
def test_the_self_check_gives_the_keras3_hint_of_a_keras2_habit(student_kit, habit, hint):
    """The self-check's failure text carries the same one-line Keras 3 hint as the grader's
    feedback (one table: tests/kitcore.py)."""
    keras = pytest.importorskip("keras")
    with pytest.raises(student_kit.ExplainedFailure) as info:
        with student_kit.explain("Problem 2 (ii): the classifier."):
            habit(keras)
    lines = [ln for ln in str(info.value.msg).splitlines() if ln.startswith("Keras 3 way:")]
    assert len(lines) == 1 and hint in lines[0], info.value.msg
    with pytest.raises(student_kit.ExplainedFailure) as info:
        with student_kit.explain("Problem 1 (ii): call."):
            iter(3)   # "'int' object is not iterable", not inside Sequential
    assert "Keras 3 way" not in str(info.value.msg)


def test_the_summary_comes_before_pytests_warnings(starter, tmp_path):
    """A warning of the student's own code still shows, after the self-check's own table."""
    import shutil
    kit = tmp_path / "kit"
    shutil.copytree(starter, kit, symlinks=True)
    text = (REPO_ROOT / "Problem_1" / "svm_tf.py").read_text()
    (kit / "Problem_1" / "svm_tf.py").write_text(text + '\nimport warnings\nwarnings.warn("a warning of my own")\n')
    code, out = check(kit, "1.vi")
    assert code == 0 and "a warning of my own" in out, out[-3000:]
    assert out.index("self-check, part by part") < out.index("warnings summary"), out[-3000:]
