"""tools/make_submission.py warns about what a grader would hit in Problem 1's svm_tf.py."""
import importlib.util

import pytest

from kit import REPO_ROOT

TOOL = REPO_ROOT / "tools" / "make_submission.py"


@pytest.fixture(scope="module")
def make_submission():
    """The students' packing tool (graders' copies of the kit do not ship it)."""
    if not TOOL.is_file():
        pytest.skip(f"{TOOL.relative_to(REPO_ROOT)} is not in this copy of the kit")
    spec = importlib.util.spec_from_file_location("make_submission", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

# The region markers, spelled so that the starter cutter does not take this file for a region.
START, END = "#" * 9 + " Your code starts here " + "#" * 9, "#" * 9 + " Your code ends here " + "#" * 9
PARAMS = f'''
def svm(data):
    params = {{
        "train_batch_size": 32,
        "eval_batch_size": 32,
        {START}
        # Problem 1 (ii): choose the hyperparameters
%s
        {END}
    }}
'''


@pytest.mark.parametrize("entries, expected", [
    ("", "does not set 'lr', 'lam'"),
    ('        "lr": 0.1,', "does not set 'lam'"),
    ('        "lr": 0.1,\n        "lam": 1e-3,', None),
])
def test_an_empty_params_dict_is_noticed(make_submission, entries, expected):
    notes = make_submission.svm_params_notes("Problem_1/svm_tf.py", PARAMS % entries)
    if expected is None:
        assert notes == []
    else:
        assert len(notes) == 1 and expected in notes[0] and "Problem 1 (ii)" in notes[0], notes


def test_stubs_and_empty_params_are_both_reported(make_submission, tmp_path):
    (tmp_path / "Problem_1").mkdir()
    stubbed = PARAMS % "" + '\ndef loss():\n    raise NotImplementedError("Problem 1 (ii): implement loss")\n'
    (tmp_path / "Problem_1" / "svm_tf.py").write_text(stubbed)
    notes = make_submission.check(tmp_path)
    assert any("still a stub: Problem 1 (ii): implement loss" in n for n in notes), notes
    assert any("does not set 'lr', 'lam'" in n for n in notes), notes
