"""Grading tests of Problem 1's svm_tf.py (grader-only: these hold reference computations).

Each part is graded on its own: the submission's code runs only in the worker of part k
(kit.worker(k)), whose svm_tf holds the submission's regions of part k with the reference's
regions of every other part. All of part (ii)'s regions (call, loss, the hyperparameters,
train_step, eval_step) are the submission's together, so its loss is trained with its own
learning rate. The probes (probes_p1.py, probes_p1_grading.py) return raw values; every
expected value and verdict is computed here.

The bars are in bars_p1.py: each below the lowest result of dev/sweep/sweep_p1.py (sane
lr / lam, mean or summed loss, 0.5 * lam, other basis functions) with a margin; the measured
figures are in docs/thresholds.md.
"""
import io
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from sklearn.svm import LinearSVC

from grader import kit
from grader.feedback import script_failure
from grader.kit import explain, load, make_problem_dir, run_script, shared_dataset
from problem_1 import bars_p1, probes_p1, probes_p1_grading
from problem_1.hog_numpy import numpy_hog_descriptor
from problem_1.p1_support import OFF_ORIGIN_SHIFT, hog_mismatch, moved, printed_epochs, toy_data

utils = load(1, "utils")

def as_column(a, n, what):
    a = np.asarray(a, dtype=np.float64)
    assert a.shape in {(n, 1), (n,)}, f"{what} has shape {a.shape}, expected ({n}, 1) (or ({n},))"
    return a.reshape(n, 1)


def feature_matrix(a, n, what, d=None):
    """Features a submission returned, checked before any work on them here (a LinearSVC fit on
    4000 nearly collinear columns does not converge: the test fails fast, charging the part)."""
    a = np.asarray(a, dtype=np.float64)
    assert a.ndim == 2 and a.shape[0] == n, f"{what} has shape {a.shape}, expected ({n}, d)"
    assert 1 <= a.shape[1] <= bars_p1.MAX_FEATURES, \
        (f"{what} has {a.shape[1]} feature columns; a basis function needs a few (at most "
         f"{bars_p1.MAX_FEATURES})")
    assert d is None or a.shape[1] == d, f"{what} has {a.shape[1]} columns, the training features {d}"
    assert np.isfinite(a).all(), f"{what} holds NaN or infinite values"
    return a


def toy(generate, n_train, n_eval, n_pred, hidden=None):
    """A toy data set from the given generator; y_true (the labels of x_pred) stays here. With
    `hidden` (a name), the draw's seed is this run's hidden one (kit.hidden_seed), so the worker
    cannot regenerate the labels of the points it predicts; without, seed 0."""
    seed = np.frombuffer(kit.hidden_seed(hidden).to_bytes(16, "big"), ">u4") if hidden else 0
    return toy_data(generate, n_train, n_eval, n_pred, seed, "test")


def known_weights(dim=3, seed=0):
    """W, b of the SVM the call tests use (the probe assigns them to the submission's SVM)."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(dim, 1)).astype(np.float32), np.array([0.3], dtype=np.float32)


# ---- (ii) SVM.call ---------------------------------------------------------------------

@pytest.mark.part("1.ii", points=2)
def test_call_training_output_is_xW_minus_b():
    with explain("Problem 1 (ii): SVM.call(x, is_prediction=False) must return the decision "
                 "values y_est = xW - b, one per data point."):
        W, b = known_weights()
        x = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
        raw = kit.worker("1.ii").call(probes_p1.call_output, W, b, x, is_prediction=False)
        out = as_column(raw, 50, "y_est")
        expected = x @ W - b
        err = np.abs(out - expected)
        assert err.max() < bars_p1.CALL_TOL, (
            f"for W = {W.ravel().round(3)}, b = {b}: y_est[0] = {out[0, 0]:.4f}, "
            f"expected xW - b = {expected[0, 0]:.4f} (largest error {err.max():.3g})")
        # The call and the loss together, as train_step uses them: y of shape (n, 1).
        y = np.where(np.random.default_rng(3).normal(size=(50, 1)) > 0, 1.0, -1.0).astype(np.float32)
        hinge = float(np.mean(np.maximum(0.0, 1.0 - y * expected)))
        value = float(np.mean(np.asarray(kit.worker("1.ii").call(probes_p1.loss_of_call, W, b, x, y, 0.0))))
        shape = np.shape(raw)
        assert value == pytest.approx(hinge, rel=bars_p1.HINGE_REL_TOL, abs=bars_p1.HINGE_ABS_TOL), (
            f"loss(SVM.call(x, is_prediction=False), y) with y of shape (50, 1) and lam = 0 is "
            f"{value:.4f}, the mean hinge loss of the 50 points is {hinge:.4f}"
            + (f": SVM.call returns shape {shape}, and y * y_est broadcasts to (50, 50); return "
               "shape (n, 1) (or flatten both in loss)" if tuple(shape) != (50, 1) else ""))


@pytest.mark.part("1.ii", points=2)
def test_call_prediction_gives_sign_labels():
    with explain("Problem 1 (ii): SVM.call(x) in the prediction case (is_prediction=True, the "
                 "default) must return the labels sgn(xW - b), each -1 or +1."):
        w = kit.worker("1.ii")
        W, b = known_weights()
        x = np.random.default_rng(2).normal(size=(200, 3)).astype(np.float32)
        score = x @ W - b
        keep = np.abs(score.ravel()) > 1e-3  # a decision value of exactly 0 may go either way
        labels = as_column(w.call(probes_p1.call_output, W, b, x, is_prediction=True), 200, "the labels")
        values = sorted(set(np.unique(labels[keep]).tolist()))
        assert set(values) <= {-1.0, 1.0}, f"the labels take the values {values[:6]}, expected -1 and +1"
        wrong = np.mean(labels[keep] != np.sign(score[keep]))
        assert wrong == 0, f"{100 * wrong:.1f}% of the labels differ from sgn(xW - b)"
        default = as_column(w.call(probes_p1.call_output, W, b, x, is_prediction=None), 200, "model(x)")
        assert np.array_equal(default[keep], labels[keep]), \
            "model(x) without is_prediction must give the labels (is_prediction=True is the default)"


# ---- (ii) loss ---------------------------------------------------------------------------

def mean_loss(y_est, y, W, lam):
    value = kit.worker("1.ii").call(probes_p1.loss_value, y_est, y, W, lam)
    return float(np.mean(np.asarray(value)))


def loss_inputs(seed, n, dim, scale=1.0, dtype=np.float32):
    """Decision values y_est (n, 1), labels y (+1 / -1, (n, 1)) and weights W (dim, 1), drawn
    in that order from default_rng(seed)."""
    rng = np.random.default_rng(seed)
    y_est = rng.normal(scale=scale, size=(n, 1)).astype(dtype)
    y = rng.choice([-1.0, 1.0], size=(n, 1)).astype(dtype)
    W = rng.normal(size=(dim, 1)).astype(dtype)
    return y_est, y, W


@pytest.mark.part("1.ii", points=2)
def test_loss_hinge_term_matches_closed_form():
    with explain("Problem 1 (ii): loss(y_est, y, W, lam) with lam = 0 must be the mean over the "
                 "batch of the hinge loss max(0, 1 - y * y_est), Eq. (1)."):
        y_est, y, W = loss_inputs(3, 64, 5, scale=2.0)
        expected = float(np.mean(np.maximum(0.0, 1.0 - y * y_est)))
        got = mean_loss(y_est, y, W, 0.0)
        assert got == pytest.approx(expected, rel=bars_p1.HINGE_REL_TOL, abs=bars_p1.HINGE_ABS_TOL), \
            f"on 64 points, half of them outside the margin: loss {got:.5f}, expected {expected:.5f}"


@pytest.mark.part("1.ii", points=2)
def test_loss_regularises_W_by_lam():
    with explain("Problem 1 (ii): the loss must add lam times the squared L2 norm of W "
                 "(lam * ||W||^2) to the mean hinge loss."):
        y_est, y, W = loss_inputs(4, 32, 7)
        hinge = np.mean(np.maximum(0.0, 1.0 - y * y_est))
        norm2 = float(np.sum(W.astype(np.float64) ** 2))
        for lam in (0.1, 0.7):
            coefficient = (mean_loss(y_est, y, W, lam) - hinge) / (lam * norm2)
            # lam * ||W||^2 as in Eq. (1); 0.5 * lam * ||W||^2 is the same problem rescaled.
            assert min(abs(coefficient - 1.0), abs(coefficient - 0.5)) < bars_p1.REGULARISER_TOL, \
                (f"with lam = {lam}, ||W||^2 = {norm2:.3f}: the loss grows by {coefficient:.4f} * lam * "
                 "||W||^2 over the mean hinge loss, expected 1 * lam * ||W||^2")


@pytest.mark.part("1.ii", points=1)
def test_loss_gradient_matches_finite_differences():
    with explain("Problem 1 (ii): the loss must be computed with TensorFlow operations, so that "
                 "GradientTape can differentiate it with respect to y_est and W."):
        ye0, y, w0 = loss_inputs(5, 16, 4, dtype=np.float64)
        # The probe differentiates tf.reduce_mean(loss(...)) with GradientTape on float64 variables.
        grads = kit.worker("1.ii").call(probes_p1_grading.loss_gradients, ye0, y, w0, 0.2)
        g_est, g_W = grads["g_est"], grads["g_W"]
        assert g_est is not None and g_W is not None, \
            "GradientTape gives no gradient (None): the loss is not computed from its tensors"

        def f(ye, w):
            return np.mean(np.maximum(0.0, 1.0 - y * ye)) + 0.2 * np.sum(w ** 2)
        eps = 1e-6
        # d/dW of lam ||W||^2 is 2 lam W (lam W with the 0.5 * lam convention).
        g = np.asarray(g_W)
        assert np.allclose(g, 2 * 0.2 * w0, atol=1e-5) or np.allclose(g, 0.2 * w0, atol=1e-5), \
            f"d loss / dW = {g.ravel().round(4)}, expected 2 * lam * W = {(0.4 * w0).ravel().round(4)}"
        num_est = np.array([(f(ye0 + eps * e, w0) - f(ye0 - eps * e, w0)) / (2 * eps)
                            for e in np.eye(16)[:, :, None]]).reshape(16, 1)
        err = np.abs(np.asarray(g_est) - num_est).max()
        assert err < 1e-5, f"d loss / d y_est differs from finite differences by up to {err:.3g}"


# ---- (ii) svm(): hyperparameters, train_step, eval_step ---------------------------------

def linear_svc_accuracy(data, y_true, f_train=None, f_pred=None):
    """scikit-learn's LinearSVC on the raw inputs, or on the features f_train / f_pred."""
    f_train = data["x_train"] if f_train is None else f_train
    f_pred = data["x_pred"] if f_pred is None else f_pred
    clf = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0)
    clf.fit(f_train, data["y_train"].ravel())
    return 100.0 * np.mean(clf.predict(f_pred) == y_true.ravel())


@pytest.mark.part("1.ii", points=3)
@pytest.mark.parametrize("generate, epochs, bar", [
    ("generate_data_lin", 10, bars_p1.LINEAR_BAR),
    # Not separable: constant-step SGD ends anywhere within a few points of the optimum,
    # while a step that does not learn stays near chance.
    ("generate_data_non_lin", 20, bars_p1.NON_LINEAR_BAR),
])
def test_training_reaches_the_accuracy_bar(generate, epochs, bar):
    kind = generate[len("generate_data_"):]
    with explain(f"Problem 1 (ii): svm() (your call, loss, lr / lam, train_step and eval_step "
                 f"together) must train an SVM that classifies the {kind} data set "
                 f"(5000 training points, {epochs} epochs) to at least {bar:g}% accuracy."):
        data, y_true = toy(getattr(utils, generate), 5000, 1000, 1000, hidden=generate)
        w = kit.worker("1.ii")
        y_pred = as_column(w.call(probes_p1.train_svm, data, epochs), 1000, "svm()'s predictions")
        accuracy = 100.0 * np.mean(y_pred == y_true)
        target = linear_svc_accuracy(data, y_true)
        assert accuracy >= bar, \
            (f"{kind} data: accuracy {accuracy:.1f}% on 1000 new points, the bar is {bar:g}% "
             f"(scikit-learn's LinearSVC reaches {target:.1f}%)")
        if kind != "lin":
            return
        # Both blobs centred on the origin: a line through it separates them, so b need not
        # move. The same data moved along (1, 1): only a line off the origin (b != 0) does.
        shift = off_origin_shift(f"{generate}-shift")
        moved_data = moved(data, shift)
        y_moved = as_column(w.call(probes_p1.train_svm, moved_data, epochs), 1000, "svm()'s predictions")
        moved_accuracy = 100.0 * np.mean(y_moved == y_true)
        assert moved_accuracy >= bar, \
            (f"the linear data moved off the origin by ({shift:+.2f}, {shift:+.2f}): accuracy "
             f"{moved_accuracy:.1f}%, the bar is {bar:g}% (scikit-learn's LinearSVC reaches "
             f"{linear_svc_accuracy(moved_data, y_true):.1f}%), while centred on the origin it reached "
             f"{accuracy:.1f}%: a separating line off the origin needs the bias b, so training must "
             "update b as well as W")


def off_origin_shift(hidden) -> float:
    """+-s, s drawn in OFF_ORIGIN_SHIFT: how far the linear set moves along (1, 1)."""
    rng = kit.hidden_rng(hidden)
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(*OFF_ORIGIN_SHIFT))


def linear_rule(x, labels) -> bool:
    """Whether labels (+1 / -1) of the points x are those of one linear rule sgn(xW - b): a
    hard-margin LinearSVC fits at least bars_p1.LINEAR_RULE_FIT of them (the true labels of the
    non-linear set, which only a forger would return, fit far fewer: docs/thresholds.md)."""
    labels = np.ravel(labels)
    if len(np.unique(labels)) < 2:
        return True
    with warnings.catch_warnings():  # a hard margin may stop short of converging: hence a bar below 1
        warnings.simplefilter("ignore")
        clf = LinearSVC(loss="hinge", C=1e4, max_iter=200000, random_state=0).fit(x, labels)
    return np.mean(clf.predict(x) == labels) >= bars_p1.LINEAR_RULE_FIT


@pytest.mark.part("1.ii", points=2)
def test_train_and_eval_metrics_are_updated():
    with explain("Problem 1 (ii): train_step must take an optimizer step and update the training "
                 "loss and accuracy; eval_step must update the evaluation loss and accuracy "
                 "(without training on the evaluation batches)."):
        data, _ = toy(utils.generate_data_non_lin, 2000, 500, 1, hidden="metrics")
        data["x_pred"] = data["x_eval"]  # eval of the last epoch uses the final weights
        w = kit.worker("1.ii")
        y_pred = as_column(w.call(probes_p1.train_svm, data, 5), 500, "svm()'s predictions")
        assert linear_rule(data["x_eval"], y_pred), \
            "svm()'s predictions on the eval points are not those of one linear decision rule sgn(xW - b)"
        epochs = printed_epochs(w.printed, 5)
        first, last = epochs[0], epochs[-1]
        assert last[1] < first[1], \
            f"the training loss does not fall: {first[1]:.4f} in epoch 1, {last[1]:.4f} in epoch 5"
        assert bars_p1.METRICS_TRAIN_FLOOR < last[2] <= 100.0, \
            f"the training accuracy of epoch 5 is {last[2]:.2f}%: it is not being measured (or no learning)"
        true_eval_accuracy = 100.0 * np.mean(y_pred == data["y_eval"])
        assert last[4] == pytest.approx(true_eval_accuracy, abs=bars_p1.PRINTED_VAL_TOL), \
            (f"the printed validation accuracy is {last[4]:.2f}%, but the final model classifies "
             f"{true_eval_accuracy:.2f}% of the eval points right")
        assert np.isfinite(last[3]) and last[3] > 0, f"the validation loss is {last[3]}"


@pytest.mark.part("1.ii", points=1)
def test_train_and_eval_metrics_are_kept_apart():
    """Eval labels flipped on purpose: a right model scores ~100% in training and ~0% in
    evaluation; metrics that mix the two batches land in between."""
    with explain("Problem 1 (ii): train_step must update only the training metrics and "
                 "eval_step only the evaluation metrics."):
        data, y_hidden = toy(utils.generate_data_lin, 2000, 500, 500, hidden="metrics-apart")
        data["y_eval"] = -data["y_eval"]
        w = kit.worker("1.ii")
        y_pred = as_column(w.call(probes_p1.train_svm, data, 5), 500, "svm()'s predictions")
        # New points whose labels only this process knows: printed lines alone cannot pass.
        learned = 100.0 * np.mean(y_pred == y_hidden)
        assert learned >= bars_p1.LEARNED_BAR, \
            (f"trained on separable data, the SVM classifies {learned:.1f}% of 500 new points right "
             f"(at least {bars_p1.LEARNED_BAR:g}% expected): train_step must train it, and eval_step must "
             "not train on the (flipped) eval labels")
        last = printed_epochs(w.printed, 5)[-1]
        train_acc, val_acc = last[2], last[4]
        assert train_acc >= bars_p1.APART_TRAIN_BAR and val_acc <= bars_p1.APART_VAL_CEILING, \
            (f"on separable data with the eval labels flipped, epoch 5 prints training accuracy "
             f"{train_acc:.2f}% (expected about 100%) and validation accuracy {val_acc:.2f}% "
             "(expected about 0%)")


@pytest.mark.part("1.ii", points=1)
def test_bias_is_not_regularised():
    """All points far outside the margin: only the regulariser acts, and it leaves b alone."""
    with explain("Problem 1 (ii): only W is regularised: with every point far outside the margin "
                 "training must leave the bias b unchanged."):
        x = np.concatenate([np.full((64, 2), 50.0), np.full((64, 2), -50.0)]).astype(np.float32)
        y = np.concatenate([np.ones((64, 1)), -np.ones((64, 1))]).astype(np.float32)
        data = {"x_train": x, "y_train": y, "x_eval": x, "y_eval": y, "x_pred": x, "name": "test"}
        # The probe starts svm()'s SVM from W = (1, 1), b = 0.5 and returns its final weights.
        trained = kit.worker("1.ii").call(probes_p1_grading.train_from_weights, data, 2,
                                          [[1.0], [1.0]], [0.5])
        assert trained["b"], "svm() built no SVM"
        b = float(np.asarray(trained["b"][0]).ravel()[0])
        assert b == pytest.approx(0.5, abs=1e-6), f"b moved from 0.5 to {b:.6f}"
        # ... while the regulariser shrinks W (the reference's by 0.8%; float32 shows 1e-7): an
        # SVM that is not trained keeps both.
        norm = float(np.linalg.norm(np.asarray(trained["W"][0], np.float64)))
        assert norm < np.sqrt(2) - 1e-6, \
            f"||W|| stayed at {norm:.6f} (from sqrt(2)): lam * ||W||^2 must shrink W during training"


# ---- decision line of ret_dec_p (given code; checked with the reference) -----------------

def spy_on_models(module, monkeypatch):
    """Record the SVM instances svm() creates (the reference's: this test is not pointed)."""
    created = []

    class Spy(module.SVM):
        def __init__(self, dim):
            super().__init__(dim)
            created.append(self)
    monkeypatch.setattr(module, "SVM", Spy)
    return created


def test_decision_line_solves_xw_minus_b(monkeypatch):
    ref = load(1, "svm_tf", source="ref")
    data, _ = toy(utils.generate_data_lin, 500, 100, 100)
    models = spy_on_models(ref, monkeypatch)
    _, slope, intercept = ref.svm(data, epochs=3, ret_dec_p=True)
    w, b = models[0].W.numpy().ravel(), float(models[0].b.numpy()[0])
    for x1 in (-2.0, 0.0, 1.5):
        x2 = slope * x1 + intercept
        assert x1 * w[0] + x2 * w[1] - b == pytest.approx(0.0, abs=1e-4)


# ---- (vi) basis functions ---------------------------------------------------------------

@pytest.mark.part("1.vi", points=3)
@pytest.mark.parametrize("kind, phi_name", [("circle", "circle_phi"), ("inner_circle", "inner_circle_phi")])
def test_basis_function_makes_data_separable(kind, phi_name):
    with explain(f"Problem 1 (vi): {phi_name}(x) must map the {kind} data (x of shape (n, 2)) to "
                 f"features of shape (n, d) in which a linear SVM separates the two classes "
                 f"(at least {bars_p1.BASIS_BAR:g}% accuracy)."):
        data, y_true = toy(lambda n: utils.generate_data_basis(kind, n), 5000, 1000, 1000, hidden=kind)
        w = kit.worker("1.vi")
        f, f_pred = w.call(probes_p1.basis_features, phi_name, data["x_train"], data["x_pred"])
        f = feature_matrix(f, 5000, f"{phi_name}'s features of 5000 points")
        f_pred = feature_matrix(f_pred, 1000, f"{phi_name}'s features of 1000 points", f.shape[1])
        svc = linear_svc_accuracy(data, y_true, f, f_pred)
        assert svc >= bars_p1.BASIS_BAR, \
            f"scikit-learn's LinearSVC on {phi_name}'s features reaches {svc:.1f}%, the bar is {bars_p1.BASIS_BAR:g}%"
        # The worker sets the seeds to 0 before the call (as set_random_seed(0) here did).
        y_pred = as_column(w.call(probes_p1.train_svm, data, 10, phi_name), 1000, "svm()'s predictions")
        accuracy = 100.0 * np.mean(y_pred == y_true)
        assert accuracy >= bars_p1.BASIS_BAR, \
            (f"the SVM (10 epochs) on {phi_name}'s features reaches {accuracy:.1f}%, the bar is "
             f"{bars_p1.BASIS_BAR:g}% (LinearSVC: {svc:.1f}%)")


@pytest.mark.parametrize("kind", ["circle", "inner_circle"])
def test_identity_features_do_not_separate_basis_sets(kind):
    data, y_true = toy(lambda n: utils.generate_data_basis(kind, n), 3000, 500, 1000)
    assert linear_svc_accuracy(data, y_true) < 80.0


# ---- (viii) get_hog_data ----------------------------------------------------------------

@pytest.fixture
def tiny_pedestrians():
    """Six small uint8 splits of random crops, sizes all different (a swapped split shows)."""
    rng = np.random.default_rng(11)
    sizes = {"train_pos": 4, "train_neg": 3, "eval_pos": 2, "eval_neg": 3, "test_pos": 3, "test_neg": 2}
    return {k: rng.integers(0, 256, size=(n, 128, 64, 3), dtype=np.uint8) for k, n in sizes.items()}


@pytest.mark.part("1.viii", points=3)
def test_get_hog_data_features_and_labels(tiny_pedestrians):
    arrays = tiny_pedestrians
    with explain("Problem 1 (viii): get_hog_data must return (x_train, y_train), (x_eval, y_eval), "
                 "(x_pred, y_true): each split's HOG descriptors, positives then negatives, with "
                 "labels +1 (pedestrian) / -1 of shape (n, 1)."):
        w = kit.worker("1.viii")
        path = w.new_dir("pedestrians") / "pedestrian_dataset.npz"  # in the worker's own folder
        np.savez(path, **arrays)
        splits = w.call(probes_p1.hog_data, path)
        assert len(splits) == 3, f"get_hog_data returned {len(splits)} items, expected 3 (x, y) pairs"
        for (x, y), name in zip(splits, ("train", "eval", "test")):
            pos, neg = arrays[name + "_pos"], arrays[name + "_neg"]
            n = len(pos) + len(neg)
            x = np.asarray(x, dtype=np.float64)
            assert x.shape == (n, 1152), \
                f"{name} split ({len(pos)} pos + {len(neg)} neg images): features of shape {x.shape}, expected ({n}, 1152)"
            y = np.asarray(y, dtype=np.float64)
            # (n,) is accepted: the given svm() reshapes the labels to (n, 1).
            assert y.shape in {(n, 1), (n,)}, f"{name} split: labels of shape {y.shape}, expected ({n}, 1)"
            expected_y = np.concatenate([np.ones(len(pos)), -np.ones(len(neg))])
            assert np.array_equal(y.ravel(), expected_y), \
                f"{name} split: labels {y.ravel().tolist()}, expected {expected_y.tolist()}"
            expected_x = numpy_hog_descriptor(np.concatenate([pos, neg]))  # HOG.py's rule, in numpy
            err = hog_mismatch(x, expected_x, bars_p1.HOG_FEATURE_TOL)
            assert err is None, \
                f"{name} split: the features are not the HOG descriptors of its images (largest difference {err:.3g})"


# ---- (ix) the whole HOG + SVM run on real photographs: an end-to-end check ------------------

@pytest.mark.slow
@pytest.mark.needs_shared
@pytest.mark.e2e("1.ix", causes=("1.ii", "1.viii"))
def test_hog_svm_end_to_end(tmp_path):
    """`python svm_tf.py --type hog`, started from another folder, with the data set in Problem_1
    (a quarter of its eval images: photographs())."""
    npz = shared_dataset("P1_pedestrians", "pedestrian_dataset.npz")
    problem = make_problem_dir(tmp_path / "kit", 1)
    np.savez(problem / "pedestrian_dataset.npz", **photographs(npz))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = run_script(elsewhere, [problem / "svm_tf.py", "--type", "hog"], timeout=280)
    assert proc.returncode == 0, "Problem 1 (ix): " + script_failure(
        "python svm_tf.py --type hog", proc, hide=[tmp_path / "kit", tmp_path])
    m = re.search(r"Test accuracy: ([\d.]+)%", proc.stdout)
    assert m, f"Problem 1 (ix): no 'Test accuracy' line in the output:\n{proc.stdout[-1500:]}"
    printed = float(m.group(1))
    # .script-home: the HOME that run_script gives the sandboxed script, not an output of it.
    landed = [p.name for p in elsewhere.iterdir() if p.name != ".script-home"]
    assert landed == [], f"Problem 1 (ix): outputs landed in the current folder: {landed}"

    # The verdict is the saved model's, computed here: its weights on the test images' HOG
    # descriptors (the given HOG.py), not the printed line.
    W, b = saved_svm_weights(kit.read_output(problem, "hog_model/svm.weights.h5", 1 << 20))
    misclassified = np.load(io.BytesIO(kit.read_output(problem, "hog_misclass_idx.npy", 1 << 20)),
                            allow_pickle=False)
    x_test, y_test, target = hog_reference(npz)
    assert W.shape == (x_test.shape[1], 1) and b.shape == (1,), \
        f"Problem 1 (ix): hog_model/svm.weights.h5 holds W {W.shape} and b {b.shape}, expected ({x_test.shape[1]}, 1) and (1,)"
    wrong = np.where(x_test @ W - b >= 0, 1.0, -1.0).ravel() != y_test
    accuracy = 100.0 * np.mean(~wrong)
    assert accuracy >= target - bars_p1.HOG_MARGIN, \
        (f"Problem 1 (ix): the saved HOG + SVM model classifies {accuracy:.2f}% of the test images "
         f"right; the bar is {target - bars_p1.HOG_MARGIN:.2f}%: the {target:.2f}% that scikit-learn's "
         f"LinearSVC reaches on the same HOG features, less a margin of {bars_p1.HOG_MARGIN:g} "
         "percentage points")
    # What the script printed and saved must be what its model does (float32 against float64
    # arithmetic may move a test image that lies on the decision boundary).
    assert abs(printed - accuracy) <= bars_p1.E2E_AGREEMENT, \
        (f"Problem 1 (ix): the script printed {printed:.2f}% test accuracy, its saved model "
         f"classifies {accuracy:.2f}% of the test images right")
    differ = set(np.asarray(misclassified).ravel().tolist()) ^ set(np.flatnonzero(wrong).tolist())
    assert len(differ) <= bars_p1.E2E_AGREEMENT / 100 * len(y_test), \
        (f"Problem 1 (ix): hog_misclass_idx.npy names {len(misclassified)} test images, the saved "
         f"model misclassifies {int(wrong.sum())}; {len(differ)} indices differ")


E2E_EVAL_EVERY = 4  # 1.ix's run gets every 4th eval photograph (they feed printed metrics only)


def photographs(npz) -> dict:
    """The photographs 1.ix's run gets: all train and test images, a quarter of the eval images
    (used only for the validation metrics it prints each epoch: the epochs take half the time)."""
    with np.load(npz) as f:
        return {k: f[k][::E2E_EVAL_EVERY] if k.startswith("eval") else f[k] for k in f.files}


def hog_reference(npz):
    """The test images' HOG descriptors (the given HOG.py) and labels, and the test accuracy of
    scikit-learn's LinearSVC on the train images' descriptors: fixed for a data set and HOG.py,
    so kept in the grader's own cache (build/grading, beside the test list) once computed."""
    import hashlib
    key = hashlib.sha256()
    for path in (Path(npz), kit.REPO_ROOT / "Problem_1" / "HOG.py"):
        key.update(path.read_bytes())
    import sklearn
    key.update(sklearn.__version__.encode())
    cache = kit.REPO_ROOT / "build" / "grading" / f"hog-reference-{key.hexdigest()[:16]}.npz"
    try:
        with np.load(cache, allow_pickle=False) as f:
            return f["x_test"], f["y_test"], float(f["target"])
    except (OSError, KeyError, ValueError):
        pass
    HOG = load(1, "HOG")
    with np.load(npz) as f:
        d = {k: f[k] for k in ("train_pos", "train_neg", "test_pos", "test_neg")}

    def split(name):
        x = np.asarray(HOG.hog_descriptor(np.concatenate([d[name + "_pos"], d[name + "_neg"]])), np.float64)
        y = np.r_[np.ones(len(d[name + "_pos"])), -np.ones(len(d[name + "_neg"]))]
        return x, y
    (x_train, y_train), (x_test, y_test) = split("train"), split("test")
    clf = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(x_train, y_train)
    target = 100.0 * np.mean(clf.predict(x_test) == y_test)
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        part = cache.with_name(cache.name + f".{os.getpid()}.tmp")
        with open(part, "wb") as f:
            np.savez(f, x_test=x_test, y_test=y_test, target=target)
        os.replace(part, cache)
    except OSError:  # a read-only checkout grades all the same
        pass
    return x_test, y_test, target


def saved_svm_weights(data: bytes):
    """W, b of an SVM saved with model.save_weights (Keras 3's .weights.h5: vars/0, vars/1)."""
    from grader import artifacts
    try:  # the file is the submission's: links, external storage and huge shapes are refused
        arrays = artifacts.h5_arrays(data, max_elements=1 << 20)
        keys = sorted((k for k in arrays if k.startswith("vars/") and k[5:].isdigit()), key=lambda k: int(k[5:]))
        found = [np.asarray(arrays[k], np.float64) for k in keys]
    except artifacts.UnsafeArtifact as exc:
        raise AssertionError(f"Problem 1 (ix): hog_model/svm.weights.h5 is refused: {exc}") from None
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise AssertionError(f"Problem 1 (ix): hog_model/svm.weights.h5 is not an SVM's saved weights ({exc})") from None
    assert len(found) == 2, f"Problem 1 (ix): hog_model/svm.weights.h5 holds {len(found)} arrays, expected W and b"
    return found[0], found[1].ravel()
