"""Self-checks of Problem 1 for students (shipped): outcomes only, no solutions.

    python check.py 1        (or: pytest tests/problem_1)

They check parts ii (SVM.call, loss, svm training), vi (the basis functions, with
scikit-learn's classifier) and viii (get_hog_data on a tiny made-up data set). They do not check
ix (`python svm_tf.py --type hog` on the real data: run it and read its test accuracy), nor
everything the graders check.

The probes that call your code (through kit.part) are in probes_p1.py; the checks are here,
with the bars they share with the graders' tests in bars_p1.py.
"""
import numpy as np
import pytest

import kit
from kit import explain, load
from problem_1 import bars_p1, probes_p1
from problem_1.hog_numpy import numpy_hog_descriptor
from problem_1.p1_support import OFF_ORIGIN_SHIFT, hog_mismatch, moved, printed_epochs, toy_data

utils = load(1, "utils")


def toy(generate, n_train=3000, n_eval=500, n_pred=1000, seed=0):
    return toy_data(generate, n_train, n_eval, n_pred, seed, "selfcheck")


@pytest.mark.part("1.ii", points=1)
def test_call_shapes_and_labels():
    with explain("Problem 1 (ii): SVM.call must return one decision value xW - b per data point "
                 "(is_prediction=False) and one label, -1 or +1, per data point (prediction)."):
        w = kit.part("1.ii")
        rng = np.random.default_rng(0)
        W = rng.normal(size=(4, 1)).astype(np.float32)
        b = np.array([0.1], dtype=np.float32)
        x = rng.normal(size=(10, 4)).astype(np.float32)
        y_est = np.asarray(w.call(probes_p1.call_output, W, b, x, is_prediction=False))
        labels = np.asarray(w.call(probes_p1.call_output, W, b, x, is_prediction=True))
        assert y_est.size == 10 and labels.size == 10, \
            f"for 10 points: {y_est.size} decision values and {labels.size} labels, expected 10 each"
        values = sorted(set(np.unique(labels).tolist()))
        assert set(values) <= {-1.0, 1.0}, f"predicted labels take the values {values[:6]}, expected -1 / +1"
        score = (x.astype(np.float64) @ W - b).ravel()
        err = np.abs(y_est.ravel() - score).max()
        assert err < bars_p1.CALL_TOL, f"the decision values differ from xW - b by up to {err:.3g}"
        # A label is the side of the hyperplane the point lies on (xW - b computed here: a
        # constant output must not hide the comparison).
        clear = np.abs(score) > 1e-3
        assert clear.any()
        wrong = int(np.sum(labels.ravel()[clear] != np.sign(score[clear])))
        assert wrong == 0, f"{wrong} of 10 labels are not the sign of their decision value"
        # Your call and your loss together, as train_step uses them (y of shape (n, 1)).
        y = np.where(rng.normal(size=(10, 1)) > 0, 1.0, -1.0).astype(np.float32)
        hinge = float(np.mean(np.maximum(0.0, 1.0 - y * score.reshape(-1, 1))))
        value = float(np.mean(w.call(probes_p1.loss_of_call, W, b, x, y, 0.0)))
        assert value == pytest.approx(hinge, rel=bars_p1.SELFCHECK_HINGE_REL_TOL), (
            f"loss(SVM.call(x, is_prediction=False), y) with y of shape (10, 1) and lam = 0 is "
            f"{value:.4f}, the mean hinge loss of the 10 points is {hinge:.4f}"
            + (f": SVM.call returns shape {y_est.shape}, and y * y_est broadcasts to (10, 10); "
               "return shape (n, 1) (or flatten both in loss)" if y_est.shape != (10, 1) else ""))


@pytest.mark.part("1.ii", points=1)
def test_loss_is_zero_outside_the_margin_without_regulariser():
    with explain("Problem 1 (ii): loss must be the mean hinge loss plus lam * ||W||^2 (Eq. (1))."):
        w = kit.part("1.ii")
        y_est = np.array([[2.0], [-3.0], [1.5]], dtype=np.float32)
        y = np.array([[1.0], [-1.0], [1.0]], dtype=np.float32)
        W = np.ones((2, 1), dtype=np.float32)
        value = float(np.mean(w.call(probes_p1.loss_value, y_est, y, W, 0.0)))
        assert value == pytest.approx(0.0, abs=1e-7), \
            f"3 points outside the margin, lam = 0: loss {value:.4f}, expected 0"
        value = float(np.mean(w.call(probes_p1.loss_value, y_est, y, W, 0.5)))
        assert value > 0.0, f"lam = 0.5, ||W||^2 = 2: loss {value:.4f}, expected lam * ||W||^2 > 0"
        # lam * ||W||^2 (Eq. (1); 0.5 * lam * ||W||^2 is the same problem rescaled).
        W2 = np.array([[2.0], [-1.0]], dtype=np.float32)
        value = float(np.mean(w.call(probes_p1.loss_value, y_est, y, W2, 0.5)))
        assert min(abs(value - 2.5), abs(value - 1.25)) < bars_p1.SELFCHECK_REGULARISER_TOL, \
            (f"3 points outside the margin, lam = 0.5, W = (2, -1): loss {value:.4f}, expected "
             "lam * ||W||^2 = 0.5 * 5 = 2.5")
        value = float(np.mean(w.call(probes_p1.loss_value, -y_est, y, W, 0.0)))
        assert value > 1.0, f"3 points on the wrong side: loss {value:.4f}, expected more than 1"
        # The hinge term itself, not just its sign: points inside the margin and on the wrong side.
        y_in = np.array([[0.5], [-0.25], [2.0]], dtype=np.float32)
        y_lab = np.array([[1.0], [-1.0], [-1.0]], dtype=np.float32)
        expected = float(np.mean(np.maximum(0.0, 1.0 - y_lab * y_in)))
        value = float(np.mean(w.call(probes_p1.loss_value, y_in, y_lab, W, 0.0)))
        assert value == pytest.approx(expected, rel=bars_p1.SELFCHECK_HINGE_REL_TOL), \
            f"hinge losses 0.5, 0.75, 3.0, lam = 0: loss {value:.4f}, expected their mean {expected:.4f}"


@pytest.mark.part("1.ii", points=1)
def test_svm_separates_the_linear_data_set():
    with explain("Problem 1 (ii): svm() must train an SVM (train_step: a gradient step of the "
                 "loss for W and b) that separates the linear data set, whichever blob is "
                 "labelled +1, also when it lies off the origin."):
        data, y_true = toy(utils.generate_data_lin)
        # The same data with the labels swapped as well: the untrained start separates at most
        # one of the two, so only training passes both.
        swapped = dict(data, y_train=-data["y_train"], y_eval=-data["y_eval"])
        accuracies = []
        for name, d, truth in (("the linear data set", data, y_true),
                               ("the linear data set with its labels swapped", swapped, -y_true)):
            y_pred = np.asarray(kit.part("1.ii").call(probes_p1.train_svm, d, 10)).reshape(-1, 1)
            accuracies.append(100.0 * np.mean(y_pred == truth))
        worst = min(accuracies)
        assert worst >= bars_p1.LINEAR_BAR, (
            f"accuracy {accuracies[0]:.1f}% on the linear data set, {accuracies[1]:.1f}% with its "
            f"labels swapped; expected at least {bars_p1.LINEAR_BAR:g}% on both")
        # Centred on the origin, a line through it separates the blobs; moved along (1, 1),
        # only a line off the origin does: b must be trained too.
        shift = float(np.mean(OFF_ORIGIN_SHIFT))
        y_pred = np.asarray(kit.part("1.ii").call(probes_p1.train_svm, moved(data, shift), 10)).reshape(-1, 1)
        accuracy = 100.0 * np.mean(y_pred == y_true)
        assert accuracy >= bars_p1.LINEAR_BAR, (
            f"moved off the origin by ({shift:g}, {shift:g}), the linear data set is classified "
            f"{accuracy:.1f}% right (expected at least {bars_p1.LINEAR_BAR:g}%; {worst:.1f}% centred "
            "on the origin): a separating line off the origin needs the bias b, so train_step must "
            "update b as well as W")


@pytest.mark.part("1.ii", points=1)
def test_printed_metrics_are_the_models():
    """The linear data with the eval labels flipped: a right model scores about 100% in
    training and about 0% in evaluation (metrics that mix the two land in between), and the
    last epoch's validation accuracy is the accuracy of the model's own labels on the eval set."""
    with explain("Problem 1 (ii): train_step must update the training metrics and eval_step the "
                 "evaluation metrics (with the predicted labels, -1 or +1), each only its own."):
        data, _ = toy(utils.generate_data_lin, 2000, 500, 1)
        data["x_pred"] = data["x_eval"]
        w = kit.part("1.ii")
        for flipped in (False, True):
            if flipped:
                data["y_eval"] = -data["y_eval"]
            y_pred = np.asarray(w.call(probes_p1.train_svm, data, 5)).reshape(-1, 1)
            _, _, train_acc, _, val_acc = printed_epochs(w.printed, 5)[-1]
            own = 100.0 * np.mean(y_pred == data["y_eval"])
            assert abs(val_acc - own) <= bars_p1.PRINTED_VAL_TOL, \
                (f"epoch 5 prints validation accuracy {val_acc:.2f}%, but the model's labels of the "
                 f"eval points{' (labels flipped)' if flipped else ''} are {own:.2f}% right: "
                 "eval_step must count the predicted labels")
        assert train_acc >= bars_p1.APART_TRAIN_BAR and val_acc <= bars_p1.APART_VAL_CEILING, \
            (f"with the eval labels flipped, epoch 5 prints training accuracy {train_acc:.2f}% "
             f"(expected about 100%) and validation accuracy {val_acc:.2f}% (expected about 0%)")


@pytest.mark.part("1.vi", points=1)
@pytest.mark.parametrize("kind, phi", [("circle", "circle_phi"), ("inner_circle", "inner_circle_phi")])
def test_custom_features_make_the_data_separable(kind, phi):
    """A linear classifier (scikit-learn's, so this checks only your basis function)."""
    from sklearn.svm import LinearSVC
    with explain(f"Problem 1 (vi): {phi} must map the {kind} data to features a linear classifier "
                 "separates."):
        data, y_true = toy(lambda n: utils.generate_data_basis(kind, n))
        f_train, f_pred = (np.asarray(f, dtype=np.float64) for f in kit.part("1.vi").call(
            probes_p1.basis_features, phi, data["x_train"], data["x_pred"]))
        # Checked before the fit (thousands of collinear columns would stall it).
        for f, x in ((f_train, data["x_train"]), (f_pred, data["x_pred"])):
            assert f.ndim == 2 and f.shape[0] == len(x) and 1 <= f.shape[1] <= bars_p1.MAX_FEATURES, \
                (f"{phi} returned features of shape {f.shape} for {len(x)} points, expected "
                 f"({len(x)}, d), d <= {bars_p1.MAX_FEATURES}")
            assert np.isfinite(f).all(), f"{phi} returned NaN or infinite features"
        assert f_pred.shape[1] == f_train.shape[1], f"{phi} returned {f_train.shape[1]} and {f_pred.shape[1]} columns"
        clf = LinearSVC(loss="hinge", max_iter=50000).fit(f_train, data["y_train"].ravel())
        accuracy = 100.0 * np.mean(clf.predict(f_pred) == y_true.ravel())
        assert accuracy >= bars_p1.BASIS_BAR, \
            f"{phi}: a linear classifier reaches only {accuracy:.1f}% on {kind} (bar {bars_p1.BASIS_BAR:g}%)"


@pytest.mark.part("1.viii", points=1)
def test_get_hog_data_shapes_and_labels():
    keys = ("train_pos", "train_neg", "eval_pos", "eval_neg", "test_pos", "test_neg")
    sizes = dict(zip(keys, (3, 2, 1, 1, 2, 1)))  # every split of its own size
    rng = np.random.default_rng(0)
    arrays = {k: rng.integers(0, 256, (n, 128, 64, 3), dtype=np.uint8) for k, n in sizes.items()}
    with explain("Problem 1 (viii): get_hog_data must return (x, y) for train, eval and test: HOG "
                 "descriptors (n, 1152) and labels (n, 1), +1 for the positives (first), -1 after."):
        w = kit.part("1.viii")
        path = w.new_dir("tiny") / "tiny.npz"  # the part's own folder
        np.savez(path, **arrays)
        splits = w.call(probes_p1.hog_data, path)
        assert len(splits) == 3, f"get_hog_data returned {len(splits)} items, expected 3 (x, y) pairs"
        for (x, y), name in zip(splits, ("train", "eval", "test")):
            n_pos, n_neg = sizes[name + "_pos"], sizes[name + "_neg"]
            x, y = np.asarray(x), np.asarray(y)
            assert x.shape == (n_pos + n_neg, 1152), \
                f"{name}: features of shape {x.shape} for {n_pos} + {n_neg} images, expected ({n_pos + n_neg}, 1152)"
            expected = [1.0] * n_pos + [-1.0] * n_neg
            # (n,) passes too: the given svm() reshapes the labels to (n, 1).
            assert y.shape in {(n_pos + n_neg, 1), (n_pos + n_neg,)} and y.ravel().tolist() == expected, \
                f"{name}: labels {y.ravel().tolist()} of shape {y.shape}, expected {expected} of shape ({n_pos + n_neg}, 1)"
            # The split's own images, through HOG.py's rule (in numpy: the given HOG.py agrees).
            own = numpy_hog_descriptor(np.concatenate([arrays[name + "_pos"], arrays[name + "_neg"]]))
            err = hog_mismatch(x, own, bars_p1.SELFCHECK_HOG_FEATURE_TOL)
            assert err is None, \
                f"{name}: the features are not the HOG descriptors of the {name} images (off by up to {err:.3g})"
