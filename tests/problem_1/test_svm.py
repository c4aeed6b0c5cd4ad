"""Self-checks of Problem 1 for students (shipped): outcomes only, no solutions.

    pytest tests/problem_1
"""
import numpy as np
import pytest

from kit import load

svm_tf = load(1, "svm_tf")
utils = load(1, "utils")
tf = pytest.importorskip("tensorflow")


def toy(generate, n_train=3000, n_eval=500, n_pred=1000, seed=0):
    np.random.seed(seed)
    x_train, y_train = generate(n_train)
    x_eval, y_eval = generate(n_eval)
    x_pred, y_true = generate(n_pred)
    return {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
            "x_pred": x_pred, "name": "selfcheck"}, y_true


@pytest.mark.part("1.ii", points=1)
def test_call_shapes_and_labels():
    model = svm_tf.SVM(4)
    x = tf.random.normal((10, 4))
    y_est = np.asarray(model(x, is_prediction=False))
    labels = np.asarray(model(x, is_prediction=True))
    assert y_est.size == 10 and labels.size == 10, "one value per data point"
    assert set(np.unique(labels)) <= {-1.0, 1.0}, "predicted labels must be -1 or +1"
    # A label is the side of the hyperplane the point lies on.
    clear = np.abs(y_est.ravel()) > 1e-3
    assert np.all(labels.ravel()[clear] == np.sign(y_est.ravel()[clear]))


@pytest.mark.part("1.ii", points=1)
def test_loss_is_zero_outside_the_margin_without_regulariser():
    y_est = tf.constant([[2.0], [-3.0], [1.5]])
    y = tf.constant([[1.0], [-1.0], [1.0]])
    W = tf.ones((2, 1))
    assert float(np.mean(svm_tf.loss(y_est, y, W, 0.0))) == pytest.approx(0.0, abs=1e-7)
    assert float(np.mean(svm_tf.loss(y_est, y, W, 0.5))) > 0.0, "lam must weigh ||W||^2"
    assert float(np.mean(svm_tf.loss(-y_est, y, W, 0.0))) > 1.0, "wrong side must cost"


@pytest.mark.part("1.ii", points=1)
def test_svm_separates_the_linear_data_set():
    data, y_true = toy(utils.generate_data_lin)
    y_pred = np.asarray(svm_tf.svm(data, epochs=10)).reshape(-1, 1)
    assert np.mean(y_pred == y_true) >= 0.98


@pytest.mark.part("1.vi", points=1)
@pytest.mark.parametrize("kind, phi", [("circle", "circle_phi"), ("inner_circle", "inner_circle_phi")])
def test_custom_features_make_the_data_separable(kind, phi):
    """A linear classifier (scikit-learn's, so this checks only your basis function)."""
    from sklearn.svm import LinearSVC
    data, y_true = toy(lambda n: utils.generate_data_basis(kind, n))
    features = lambda x: np.asarray(getattr(svm_tf, phi)(x), dtype=np.float64)
    clf = LinearSVC(loss="hinge", max_iter=50000).fit(features(data["x_train"]), data["y_train"].ravel())
    accuracy = np.mean(clf.predict(features(data["x_pred"])) == y_true.ravel())
    assert accuracy >= 0.97, f"{phi}: a linear classifier reaches only {100 * accuracy:.1f}% on {kind}"
