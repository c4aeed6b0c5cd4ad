"""docs/grading.md lists, for every graded test, what it takes from the worker and what it
computes itself: the list must name exactly the graded tests (a new one is added there)."""
import ast
import re

from grader import layout


def graded_tests() -> set[str]:
    names = set()
    for path in sorted(layout.TESTS.glob("problem_*/test_*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef) and any(
                    re.search(r"mark\.(part|e2e)\(", ast.unparse(d)) for d in node.decorator_list):
                names.add(node.name)
    return names


def test_every_graded_test_says_what_it_takes_from_the_worker():
    text = (layout.REPO_ROOT / "docs" / "grading.md").read_text(encoding="utf-8")
    section = text.split("## What comes from the worker, and what the grader computes", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"^\| `(test_\w+)`", section, re.M))
    graded = graded_tests()
    assert len(graded) > 30
    assert graded - listed == set(), f"graded tests missing from docs/grading.md: {sorted(graded - listed)}"
    assert listed - graded == set(), f"docs/grading.md lists tests that are not graded: {sorted(listed - graded)}"


FORGED_MAIN = '''

def main(argv=None):  # prints what the end-to-end check looks for, trains nothing
    model = SVM(1152)
    model(tf.zeros((1, 1152)))
    maybe_makedirs(HOG_MODEL_PATH.parent)
    model.save_weights(str(HOG_MODEL_PATH))
    np.save(MISCLASS_PATH, np.zeros(0, dtype=int))
    print("Test accuracy: 100.00% on 200 test images")


if __name__ == "__main__":
    main()
'''


def test_an_end_to_end_check_judges_the_saved_model_not_the_printed_line(tmp_path):
    """1.ix: a svm_tf.py whose main only prints the accuracy line and saves an untrained SVM
    fails the check, which applies the saved weights to the test images itself."""
    import subprocess
    import sys

    from grader.kit import shared_dataset
    shared_dataset("P1_pedestrians", "pedestrian_dataset.npz")  # skips, saying so, without the data
    text = (layout.REPO_ROOT / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")
    text = text[:text.rindex('if __name__ == "__main__":')] + FORGED_MAIN
    (tmp_path / "Problem_1").mkdir()
    (tmp_path / "Problem_1" / "svm_tf.py").write_text(text, encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/problem_1/test_svm_grading.py", "-k", "end_to_end",
                           f"--kit-root={tmp_path}"], cwd=layout.REPO_ROOT, capture_output=True,
                          text=True, timeout=600)
    assert "1 failed" in proc.stdout, proc.stdout[-3000:]
    assert "the saved HOG + SVM model classifies" in proc.stdout, proc.stdout[-3000:]


def test_outputs_are_read_without_following_a_link(tmp_path):
    """kit.read_output: what a script wrote, never through a link (at the file or a folder
    above it), never more than its limit."""
    import os

    import pytest

    from grader import kit
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "model.h5").write_bytes(b"weights")
    secret = tmp_path / "secret"
    secret.write_bytes(b"root only")
    os.symlink(secret, tmp_path / "out" / "link.h5")
    os.symlink(tmp_path / "out", tmp_path / "linked")
    assert kit.read_output(tmp_path, "out/model.h5") == b"weights"
    for rel, why in (("out/link.h5", "not a plain file"), ("linked/model.h5", "not a plain file"),
                     ("out/none.h5", "no out/none.h5")):
        with pytest.raises(AssertionError, match=why):
            kit.read_output(tmp_path, rel)
    with pytest.raises(AssertionError, match="at most 3"):
        kit.read_output(tmp_path, "out/model.h5", 3)
