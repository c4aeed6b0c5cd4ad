"""What a student reads: no pytest internals, no class names of the grader, no grader paths."""
import pytest

from grader import events, feedback
from grader.sandbox import policy


def test_assertion_rewrite_dumps_are_left_out():
    rewritten = AssertionError("the accuracy is 50.0%, the bar is 97%\nassert np.False_\n"
                               " +  where np.False_ = <function all at 0x7f3a>(array([False]))")
    assert feedback.what_it_did(rewritten) == "the accuracy is 50.0%, the bar is 97%"
    assert feedback.what_it_did(AssertionError("assert 0.5 >= 0.97")) == "a check failed"
    assert feedback.what_it_did(AssertionError("two\nlines")) == "two\nlines"


def test_the_failure_class_name_is_not_part_of_a_message():
    for raw in ("grader.feedback.ExplainedFailure: Problem 1 (ii): loss must ...",
                "kit.ExplainedFailure: Problem 1 (ii): loss must ...", "Failed: Problem 1 (ii): loss must ..."):
        assert events._OUTCOME_PREFIX.sub("", raw) == "Problem 1 (ii): loss must ..."


def test_explain_puts_the_sentence_first():
    with pytest.raises(feedback.ExplainedFailure) as info:
        with feedback.explain("Problem 1 (vi): circle_phi must separate the circle data."):
            assert False, "accuracy 50.0% with your features"
    assert str(info.value.msg).startswith("Problem 1 (vi): circle_phi must separate the circle data.\n"
                                          "What the submission did: accuracy 50.0% with your features")


@pytest.mark.parametrize("rc, words", [(-11, "out of memory"), (-9, "out of memory"), (-6, "out of memory"),
                                       (-24, "CPU-time limit"), (-25, "file-size limit"), (3, "exit status 3")])
def test_a_crash_is_explained_in_the_students_terms(rc, words):
    text = policy.describe_exit(rc, "the script")
    assert text.startswith("the script") and words in text
    if words == "out of memory":
        assert f"{policy.MEMORY_GB:g} GiB" in text and "smaller batches" in text
