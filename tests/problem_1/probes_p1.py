"""Probes of Problem 1's self-checks: each calls your code for one check (see tests/kit.py).

Each probe builds the inputs the submission's function takes (tensors, the SVM with given
weights), calls it and returns what it returned: no checks, no expected values (the tests
in test_svm.py / test_svm_grading.py decide). TensorFlow is imported inside the probes, where
they run, so that the test process itself starts without it (seconds saved per check).
"""
import kit


def _svm(W, b):
    """The submission's SVM with the weights W, b."""
    model = kit.module("svm_tf").SVM(W.shape[0])
    model.W.assign(W)
    model.b.assign(b)
    return model


def call_output(W, b, x, is_prediction=False):
    """SVM.call on an SVM with weights W, b: model(x, is_prediction=...); None: model(x)."""
    import tensorflow as tf
    model = _svm(W, b)
    if is_prediction is None:  # the call's own default
        return model(tf.constant(x))
    return model(tf.constant(x), is_prediction=is_prediction)


def loss_value(y_est, y, W, lam):
    """loss(y_est, y, W, lam) on constant tensors, as it returned it."""
    import tensorflow as tf
    svm_tf = kit.module("svm_tf")
    return svm_tf.loss(tf.constant(y_est), tf.constant(y), tf.constant(W), lam)


def loss_of_call(W, b, x, y, lam):
    """loss(model(x, is_prediction=False), y, model.W, lam), as train_step computes it."""
    import tensorflow as tf
    model = _svm(W, b)
    return kit.module("svm_tf").loss(model(tf.constant(x), is_prediction=False), tf.constant(y), model.W, lam)


def train_svm(data, epochs, phi_name=None):
    """svm(data, epochs=epochs) with the basis function named phi_name (None: svm's default);
    what it printed comes back in w.printed."""
    svm_tf = kit.module("svm_tf")
    if phi_name is None:
        return svm_tf.svm(data, epochs=epochs)
    return svm_tf.svm(data, basis_function=getattr(svm_tf, phi_name), epochs=epochs)


def basis_features(phi_name, *xs):
    """[phi(x) for x in xs] for the basis function named phi_name."""
    svm_tf = kit.module("svm_tf")
    phi = getattr(svm_tf, phi_name)
    return [phi(x) for x in xs]


def hog_data(path):
    """get_hog_data(path) as it returned it."""
    svm_tf = kit.module("svm_tf")
    return svm_tf.get_hog_data(str(path))
