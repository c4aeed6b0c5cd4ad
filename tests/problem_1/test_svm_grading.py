"""Grading tests of Problem 1's svm_tf.py (grader-only: these hold reference computations).

Each part is graded on its own: where a test needs another graded part, it takes the
repository's reference for it (source="ref").
"""
import re

import numpy as np
import pytest
from sklearn.svm import LinearSVC

from kit import load, make_problem_dir, run_script, shared_dataset

svm_tf = load(1, "svm_tf")
ref = load(1, "svm_tf", source="ref")
utils = load(1, "utils")
tf = pytest.importorskip("tensorflow")


def as_column(a, n):
    a = np.asarray(a, dtype=np.float64)
    assert a.shape in {(n, 1), (n,)}, f"expected shape ({n}, 1), got {a.shape}"
    return a.reshape(n, 1)


def toy(generate, n_train, n_eval, n_pred, seed=0):
    np.random.seed(seed)
    x_train, y_train = generate(n_train)
    x_eval, y_eval = generate(n_eval)
    x_pred, y_true = generate(n_pred)
    return {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
            "x_pred": x_pred, "name": "test"}, y_true


def known_model(module, dim=3, seed=0):
    rng = np.random.default_rng(seed)
    model = module.SVM(dim)
    W = rng.normal(size=(dim, 1)).astype(np.float32)
    b = np.array([0.3], dtype=np.float32)
    model.W.assign(W)
    model.b.assign(b)
    return model, W, b


# ---- (ii) SVM.call ---------------------------------------------------------------------

@pytest.mark.part("1.ii", points=2)
def test_call_training_output_is_xW_minus_b():
    model, W, b = known_model(svm_tf)
    x = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
    out = as_column(model(tf.constant(x), is_prediction=False), 50)
    np.testing.assert_allclose(out, x @ W - b, rtol=1e-5, atol=1e-5)


@pytest.mark.part("1.ii", points=2)
def test_call_prediction_gives_sign_labels():
    model, W, b = known_model(svm_tf)
    x = np.random.default_rng(2).normal(size=(200, 3)).astype(np.float32)
    score = x @ W - b
    keep = np.abs(score.ravel()) > 1e-3  # a decision value of exactly 0 may go either way
    labels = as_column(model(tf.constant(x), is_prediction=True), 200)
    assert set(np.unique(labels[keep])) <= {-1.0, 1.0}
    np.testing.assert_array_equal(labels[keep], np.sign(score[keep]))
    # The default of is_prediction is the prediction case.
    np.testing.assert_array_equal(as_column(model(tf.constant(x)), 200)[keep], labels[keep])


# ---- (ii) loss ---------------------------------------------------------------------------

def mean_loss(y_est, y, W, lam):
    value = svm_tf.loss(tf.constant(y_est), tf.constant(y), tf.constant(W), lam)
    return float(np.mean(np.asarray(value)))


@pytest.mark.part("1.ii", points=2)
def test_loss_hinge_term_matches_closed_form():
    rng = np.random.default_rng(3)
    y_est = rng.normal(scale=2.0, size=(64, 1)).astype(np.float32)
    y = rng.choice([-1.0, 1.0], size=(64, 1)).astype(np.float32)
    W = rng.normal(size=(5, 1)).astype(np.float32)
    expected = np.mean(np.maximum(0.0, 1.0 - y * y_est))
    assert 0 < np.mean(1.0 - y * y_est < 0) < 1, "the fixture must have points on both sides"
    assert mean_loss(y_est, y, W, 0.0) == pytest.approx(expected, rel=1e-5, abs=1e-6)


@pytest.mark.part("1.ii", points=2)
def test_loss_regularises_W_by_lam():
    rng = np.random.default_rng(4)
    y_est = rng.normal(size=(32, 1)).astype(np.float32)
    y = rng.choice([-1.0, 1.0], size=(32, 1)).astype(np.float32)
    W = rng.normal(size=(7, 1)).astype(np.float32)
    hinge = np.mean(np.maximum(0.0, 1.0 - y * y_est))
    norm2 = float(np.sum(W.astype(np.float64) ** 2))
    for lam in (0.1, 0.7):
        coefficient = (mean_loss(y_est, y, W, lam) - hinge) / (lam * norm2)
        # lam * ||W||^2 as in Eq. (1); 0.5 * lam * ||W||^2 is the same problem rescaled.
        assert min(abs(coefficient - 1.0), abs(coefficient - 0.5)) < 1e-4, \
            f"the loss grows by {coefficient:.4f} * lam * ||W||^2, expected lam * ||W||^2"


@pytest.mark.part("1.ii", points=1)
def test_loss_gradient_matches_finite_differences():
    rng = np.random.default_rng(5)
    y_est = tf.Variable(rng.normal(size=(16, 1)).astype(np.float64))
    y = tf.constant(rng.choice([-1.0, 1.0], size=(16, 1)))
    W = tf.Variable(rng.normal(size=(4, 1)))
    with tf.GradientTape() as tape:
        value = tf.reduce_mean(svm_tf.loss(y_est, y, W, 0.2))
    g_est, g_W = tape.gradient(value, [y_est, W])
    assert g_est is not None and g_W is not None, "the loss must be differentiable in TensorFlow"

    def f(ye, w):
        return np.mean(np.maximum(0.0, 1.0 - y.numpy() * ye)) + 0.2 * np.sum(w ** 2)
    eps, ye0, w0 = 1e-6, y_est.numpy(), W.numpy()
    # d/dW of lam ||W||^2 is 2 lam W (lam W with the 0.5 * lam convention).
    assert np.allclose(g_W.numpy(), 2 * 0.2 * w0, atol=1e-5) or \
        np.allclose(g_W.numpy(), 0.2 * w0, atol=1e-5)
    num_est = np.array([(f(ye0 + eps * e, w0) - f(ye0 - eps * e, w0)) / (2 * eps)
                        for e in np.eye(16)[:, :, None]]).reshape(16, 1)
    np.testing.assert_allclose(g_est.numpy(), num_est, atol=1e-5)


# ---- (ii) train_step, eval_step, hyperparameters ---------------------------------------

@pytest.fixture
def reference_model_and_loss(monkeypatch):
    """svm() of the submission, with the reference SVM.call and loss (graded separately)."""
    monkeypatch.setattr(svm_tf.SVM, "call", ref.SVM.call)
    monkeypatch.setattr(svm_tf, "loss", ref.loss)


def linear_svc_accuracy(data, y_true, features=lambda x: x):
    clf = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0)
    clf.fit(features(data["x_train"]), data["y_train"].ravel())
    return 100.0 * np.mean(clf.predict(features(data["x_pred"])) == y_true.ravel())


@pytest.mark.part("1.ii", points=3)
@pytest.mark.parametrize("generate, epochs, tolerance", [
    ("generate_data_lin", 10, 2.0),
    # Not separable: constant-step SGD ends anywhere within a few points of the optimum,
    # while a step that does not learn stays near 50%.
    ("generate_data_non_lin", 20, 5.0),
])
def test_training_reaches_linear_svc_accuracy(generate, epochs, tolerance, reference_model_and_loss):
    data, y_true = toy(getattr(utils, generate), 5000, 1000, 1000)
    y_pred = as_column(svm_tf.svm(data, epochs=epochs), 1000)
    accuracy = 100.0 * np.mean(y_pred == y_true)
    target = linear_svc_accuracy(data, y_true)
    assert accuracy >= target - tolerance, \
        f"{generate}: SVM accuracy {accuracy:.1f}% vs scikit-learn's LinearSVC {target:.1f}%"


EPOCH_RE = re.compile(r"Epoch (\d+), Loss: ([-\d.naninf]+), Accuracy: ([\d.]+)%, "
                      r"Val Loss: ([-\d.naninf]+), Val Accuracy: ([\d.]+)%")


@pytest.mark.part("1.ii", points=2)
def test_train_and_eval_metrics_are_updated(reference_model_and_loss, capsys):
    data, _ = toy(utils.generate_data_non_lin, 2000, 500, 1)
    data["x_pred"] = data["x_eval"]  # eval of the last epoch uses the final weights
    y_pred = as_column(svm_tf.svm(data, epochs=5), 500)
    epochs = [tuple(map(float, m.groups())) for m in EPOCH_RE.finditer(capsys.readouterr().out)]
    assert len(epochs) == 5, "expected one 'Epoch ...' line per epoch"
    first, last = epochs[0], epochs[-1]
    assert last[1] < first[1], "the training loss should fall"
    assert 50.0 < last[2] <= 100.0, "the training accuracy is not being measured"
    true_eval_accuracy = 100.0 * np.mean(y_pred == data["y_eval"])
    assert last[4] == pytest.approx(true_eval_accuracy, abs=0.11), \
        "the printed validation accuracy is not the accuracy of the eval batches"


def spy_on_models(module, monkeypatch, W=None, b=None):
    """Record the SVM instances svm() creates (optionally starting from given weights)."""
    created = []

    class Spy(ref.SVM):
        def __init__(self, dim):
            super().__init__(dim)
            if W is not None:
                self.W.assign(np.asarray(W, dtype=np.float32))
                self.b.assign(np.asarray(b, dtype=np.float32))
            created.append(self)
    monkeypatch.setattr(module, "SVM", Spy)
    return created


@pytest.mark.part("1.ii", points=1)
def test_bias_is_not_regularised(reference_model_and_loss, monkeypatch):
    """All points far outside the margin: only the regulariser acts, and it leaves b alone."""
    x = np.concatenate([np.full((64, 2), 50.0), np.full((64, 2), -50.0)]).astype(np.float32)
    y = np.concatenate([np.ones((64, 1)), -np.ones((64, 1))]).astype(np.float32)
    data = {"x_train": x, "y_train": y, "x_eval": x, "y_eval": y, "x_pred": x, "name": "test"}
    models = spy_on_models(svm_tf, monkeypatch, W=[[1.0], [1.0]], b=[0.5])
    svm_tf.svm(data, epochs=2)
    assert float(models[0].b.numpy()[0]) == pytest.approx(0.5, abs=1e-6), "b must not be regularised"


# ---- decision line of ret_dec_p (given code; checked with the reference) -----------------

def test_decision_line_solves_xw_minus_b(monkeypatch):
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
    data, y_true = toy(lambda n: utils.generate_data_basis(kind, n), 5000, 1000, 1000)
    phi = getattr(svm_tf, phi_name)
    features = lambda x: np.asarray(phi(x), dtype=np.float64)
    f = features(data["x_train"])
    assert f.ndim == 2 and f.shape[0] == 5000, f"{phi_name} must return (n, d) features, got {f.shape}"
    svc = linear_svc_accuracy(data, y_true, features)
    assert svc >= 97.0, f"LinearSVC on {phi_name}'s features reaches only {svc:.1f}%"
    tf.keras.utils.set_random_seed(0)
    y_pred = as_column(ref.svm(data, basis_function=phi, epochs=10), 1000)
    accuracy = 100.0 * np.mean(y_pred == y_true)
    assert accuracy >= 97.0, f"the SVM on {phi_name}'s features reaches only {accuracy:.1f}%"


@pytest.mark.parametrize("kind", ["circle", "inner_circle"])
def test_identity_features_do_not_separate_basis_sets(kind):
    data, y_true = toy(lambda n: utils.generate_data_basis(kind, n), 3000, 500, 1000)
    assert linear_svc_accuracy(data, y_true) < 90.0


# ---- (viii) get_hog_data ----------------------------------------------------------------

@pytest.fixture
def tiny_pedestrians(tmp_path, monkeypatch):
    rng = np.random.default_rng(11)
    sizes = {"train_pos": 4, "train_neg": 3, "eval_pos": 2, "eval_neg": 3, "test_pos": 3, "test_neg": 2}
    arrays = {k: rng.integers(0, 256, size=(n, 128, 64, 3), dtype=np.uint8) for k, n in sizes.items()}
    np.savez(tmp_path / "pedestrian_dataset.npz", **arrays)
    monkeypatch.chdir(tmp_path)
    return tmp_path / "pedestrian_dataset.npz", arrays


@pytest.mark.part("1.viii", points=3)
def test_get_hog_data_features_and_labels(tiny_pedestrians):
    HOG = load(1, "HOG")
    path, tiny_pedestrians = tiny_pedestrians
    splits = svm_tf.get_hog_data(str(path))
    assert len(splits) == 3, "get_hog_data returns (train, eval, pred) pairs"
    for (x, y), name in zip(splits, ("train", "eval", "test")):
        pos, neg = tiny_pedestrians[name + "_pos"], tiny_pedestrians[name + "_neg"]
        n = len(pos) + len(neg)
        x = np.asarray(x, dtype=np.float64)
        assert x.shape == (n, 1152), f"{name}: features of shape {x.shape}, expected ({n}, 1152)"
        y = np.asarray(y, dtype=np.float64)
        assert y.shape == (n, 1), f"{name}: labels of shape {y.shape}, expected ({n}, 1)"
        expected_y = np.concatenate([np.ones(len(pos)), -np.ones(len(neg))]).reshape(n, 1)
        np.testing.assert_array_equal(y, expected_y, err_msg=f"{name}: labels +1 (pos) then -1 (neg)")
        expected_x = np.asarray(HOG.hog_descriptor(np.concatenate([pos, neg])), dtype=np.float64)
        np.testing.assert_allclose(x, expected_x, atol=1e-5,
                                   err_msg=f"{name}: features are not the HOG of the {name} images")


# ---- (ix) the whole HOG + SVM run on real photographs ------------------------------------

@pytest.mark.slow
@pytest.mark.needs_shared
@pytest.mark.part("1.ix", points=3)
def test_hog_svm_end_to_end_matches_linear_svc(tmp_path):
    npz = shared_dataset("P1_pedestrians", "pedestrian_dataset.npz")
    problem = make_problem_dir(tmp_path, 1)
    proc = run_script(problem, ["svm_tf.py", "--type", "hog", "--data", npz], timeout=280)
    assert proc.returncode == 0, \
        f"Problem 1 (ix): `python svm_tf.py --type hog` failed:\n{proc.stdout[-1500:]}\n{proc.stderr[-2500:]}"
    m = re.search(r"Test accuracy: ([\d.]+)%", proc.stdout)
    assert m, f"Problem 1 (ix): no 'Test accuracy' line in the output:\n{proc.stdout[-1500:]}"
    accuracy = float(m.group(1))
    assert (problem / "hog_model" / "svm.weights.h5").is_file(), "Problem 1 (ix): no saved model"
    misclassified = np.load(problem / "hog_misclass_idx.npy")

    HOG = load(1, "HOG")
    with np.load(npz) as f:
        d = {k: f[k] for k in f.files}
    def split(name):
        x = np.asarray(HOG.hog_descriptor(np.concatenate([d[name + "_pos"], d[name + "_neg"]])))
        y = np.r_[np.ones(len(d[name + "_pos"])), -np.ones(len(d[name + "_neg"]))]
        return x, y
    (x_train, y_train), (x_test, y_test) = split("train"), split("test")
    clf = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(x_train, y_train)
    target = 100.0 * np.mean(clf.predict(x_test) == y_test)
    assert accuracy >= target - 1.0, \
        f"Problem 1 (ix): HOG + SVM test accuracy {accuracy:.2f}% vs LinearSVC {target:.2f}%"
    assert len(misclassified) == round((100.0 - accuracy) / 100.0 * len(y_test))
