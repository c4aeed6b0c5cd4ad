"""What a student reads: no pytest internals, no class names of the grader, no grader paths."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from grader import events, feedback
from grader.sandbox import limits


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
    text = limits.describe_exit(rc, "the script")
    assert text.startswith("the script") and words in text
    if words == "out of memory":
        assert f"{limits.MEMORY_GB:g} GiB" in text and "smaller batches" in text


SENTENCE = "Problem 1 (ii): loss must return the soft-margin SVM loss."


def test_an_error_of_the_tests_own_code_is_the_graders_not_the_submissions():
    """The test's own computation raised (no frame of the submission's, nothing from its worker):
    the student reads that the grader failed, never "What the submission did"; the test fails."""
    with pytest.raises(feedback.ExplainedFailure) as info:
        with feedback.explain(SENTENCE):
            int("the test's own mistake")
    text = str(info.value.msg)
    print(text)
    assert text.startswith(SENTENCE + "\nThe grader itself failed in this check: raised ValueError: ")
    assert "not your code" in text and "tell the course staff" in text
    assert "What the submission did" not in text and "Where, in your code" not in text
    assert info.value.grader_error and "the grader itself failed" in info.value.sentence


def test_errors_of_the_submission_are_still_the_submissions():
    from grader.sandbox import client
    raised = client.raised({"type": "ValueError", "module": "builtins", "message": "shapes differ"})
    for exc in (raised, client.WorkerFailed("the worker process ended"), AssertionError("loss 0.3, expected 0.5")):
        with pytest.raises(feedback.ExplainedFailure) as info:
            with feedback.explain(SENTENCE):
                raise exc
        assert "What the submission did: " in str(info.value.msg) and not info.value.grader_error
    with pytest.raises(feedback.ExplainedFailure) as info:   # the test's own error about what
        with feedback.explain(SENTENCE):                       # the submission raised
            try:
                raise raised
            except ValueError:
                raise KeyError("pairs") from None
    assert not info.value.grader_error


def test_results_mark_a_grader_error_and_count_it_as_a_failure():
    from grader import results
    tests = [{"nodeid": "tests/problem_1/test_svm.py::test_x", "part": "1.ii", "points": 2.0, "e2e": False,
              "file": "tests/problem_1/test_svm.py"}]
    runs = {1: {"results": {tests[0]["nodeid"]: {"outcome": "failed", "grader_error": True,
                                                  "sentence": "S (the grader itself failed ...)",
                                                  "message": "S\nThe grader itself failed in this check: ..."}}}}
    doc = results.merge(tests, runs)
    (t,) = doc["tests"]
    assert t["outcome"] == "failed" and t["score"] == 0 and t["grader_error"] is True
    assert "the grader itself failed" in t["summary"]
    runs[1]["results"][tests[0]["nodeid"]] = {"outcome": "passed", "message": ""}
    assert results.merge(tests, runs)["tests"][0]["grader_error"] is False


def test_the_grader_error_helper():
    """Run by the test below only: a test whose own code raises inside explain()."""
    if not os.environ.get("KIT_GRADER_ERROR_HELPER"):
        pytest.skip("run by test_the_results_file_marks_a_grader_error")
    with feedback.explain(SENTENCE):
        int("the test's own mistake")


def run_helper(tmp_path, helper, switch):
    """The results record of this file's test `helper`, run alone by a pytest of its own with the
    environment variable `switch` set to 1 (the helper skips without it)."""
    out = tmp_path / "r.json"
    env = dict(os.environ, **{switch: "1"})
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--results-json={out}",
                    f"{__file__}::{helper}"], env=env, capture_output=True, timeout=300,
                   cwd=Path(__file__).resolve().parents[2])
    (record,) = json.loads(out.read_text()).values()
    return record


def test_the_results_file_marks_a_grader_error(tmp_path):
    record = run_helper(tmp_path, "test_the_grader_error_helper", "KIT_GRADER_ERROR_HELPER")
    assert record["outcome"] == "failed" and record["grader_error"] is True
    assert "the grader itself failed" in record["sentence"] and "not your code" in record["message"]


def test_the_layouts_helper():
    """Run by the test below (pytest rewrites this file's assertions): a failure that quotes
    the rewritten assertions of several tries, as the per-layout checks of Problem 2 report."""
    if os.environ.get("KIT_REWRITE_HELPER") != "1":
        pytest.skip("run by test_no_results_message_holds_pytest_internals")
    import numpy as np
    errors = []
    for layout in ("Sequential([base, classifier, softmax])", "Sequential([base, retrain_model])"):
        try:
            M = np.array([[0.5, -0.25], [0.0, 1.0]])
            assert np.all(M >= 0), f"M is never negative; min(M) = {M.min():.3g}"
        except AssertionError as exc:
            errors.append(f"  with the full model {layout}: AssertionError: {exc}")
    with feedback.explain("Problem 2 (xii): M_ij = max_c |w_ijc|."):
        pytest.fail("wrong for every model layout:\n" + "\n".join(errors), pytrace=False)


def test_no_results_message_holds_pytest_internals(tmp_path):
    record = run_helper(tmp_path, "test_the_layouts_helper", "KIT_REWRITE_HELPER")
    assert record["outcome"] == "failed"
    message = record["message"]
    assert "np.False_" not in message and "<function" not in message and "where" not in message, message
    # The failures' own messages stay, one per layout.
    assert message.count("M is never negative; min(M) = -0.25") == 2, message


# ---- what a student is shown: short lines, their own frames, no grader paths ------------------

SANDBOX_TRACEBACK = """Loading the data...
Traceback (most recent call last):
  File "/tmp/kit-sandbox-1a2b/runner/entry.py", line 88, in <module>
    run()
  File "{kit}/Problem_1/svm_tf.py", line 300, in <module>
    main()
  File "{kit}/Problem_1/svm_tf.py", line 280, in main
    svm(data)
  File "{repo}/grader/sandbox/worker/entry.py", line 3, in f
    raise ValueError("x")
ValueError: labels of shape (7,) {long}
"""


def test_a_failed_script_shows_its_own_frames_and_the_error_only(tmp_path):
    from types import SimpleNamespace
    kit = tmp_path / "kit"
    err = SANDBOX_TRACEBACK.format(kit=kit, repo=feedback.layout.REPO_ROOT, long="0, " * 500)
    proc = SimpleNamespace(returncode=1, stdout="Epoch 1, Loss: 0.5\n" * 30, stderr=err)
    text = feedback.script_failure("python svm_tf.py --type hog", proc, hide=[kit, tmp_path])
    assert text.startswith("`python svm_tf.py --type hog` exited with status 1.")
    assert "  Problem_1/svm_tf.py, line 300, in <module>" in text and "line 280, in main" in text
    assert "entry.py" not in text and "ValueError: labels of shape (7,)" in text
    assert text.count("Epoch 1") == 10 and "Loading the data..." in text
    assert feedback.message_faults(text, [tmp_path]) == [], text
    # The raw output breaks every rule the summary keeps.
    raw = feedback.message_faults(proc.stdout + err, [tmp_path])
    assert any("characters" in f for f in raw) and any("frame of the grader" in f for f in raw)
    assert any("path of the grader's machine" in f for f in raw)


def test_long_lines_are_summarised_on_both_sides():
    from grader.sandbox.worker import messages
    line = "labels [" + "1.0, " * 400 + "]"
    short = messages.short_lines(f"first\n{line}\nlast")
    first, middle, last = short.split("\n")
    assert (first, last) == ("first", "last") and len(middle) <= messages.MAX_LINE
    assert f"({len(line) - (messages.MAX_LINE - 40)} more characters)" in middle
    exc = AssertionError(line)
    assert max(map(len, feedback.failure_text(exc, "Problem 1 (viii): ...").split("\n"))) <= messages.MAX_LINE


def test_no_gradients_points_at_the_loss_not_the_optimizer():
    """Keras says "No gradients provided for any variable" at apply_gradients; the cause is a
    loss that does not reach the weights (a stop_gradient over all of it)."""
    tf = pytest.importorskip("tensorflow")
    keras = pytest.importorskip("keras")
    v, opt = tf.Variable(1.0), keras.optimizers.SGD(0.1)
    with pytest.raises(ValueError) as info:
        with tf.GradientTape() as tape:
            loss = tf.stop_gradient(v * 2.0)
        opt.apply_gradients(zip(tape.gradient(loss, [v]), [v]))
    text = feedback.failure_text(info.value, "Problem 3 (v): the Critic must learn.")
    assert "No gradient reached any weight from your loss" in text and "tf.stop_gradient" in text, text
