"""Probes of Problem 2's grading tests (grader-only): they run in the worker of their part.

They build the models a submission's retrain() may build (the layouts students write) from the
stand-ins of p2_support.py, call the submission and return raw values (arrays, printed text,
weights): every check and every expected value is in test_p2_grading.py, which builds the same
stand-ins itself (a weight sum returned here shows that both sides built the same network).
"""
import os

import numpy as np

from grader.sandbox.worker import runtime
from problem_2.p2_support import IMG_SIZE, colour_base, tiny_base, weight_sum
from problem_2.probes_p2 import find_classifier, run_retrain

LAYOUTS = ("Sequential([base, classifier, softmax])", "Sequential([base, retrain_model])",
           "Sequential([base, classifier with softmax activation])")


def make_base(base="tiny", seed=0):
    return colour_base() if base == "colour" else tiny_base(seed=seed)


def full_model(base, kernel, bias, layout=LAYOUTS[0]):
    """The full model in one of the layouts students write, with classifier weights (kernel, bias),
    compiled as retrain.py saves it (classify may call model.evaluate)."""
    import keras

    n_features, n_classes = kernel.shape
    if layout == LAYOUTS[0]:
        classifier = keras.layers.Dense(n_classes, name="classifier")
        model = keras.Sequential([base, classifier, keras.layers.Softmax()])
    elif layout == LAYOUTS[1]:
        features = keras.Input((n_features,))
        classifier = keras.layers.Dense(n_classes, name="classifier")
        head = keras.Model(features, keras.layers.Softmax()(classifier(features)))
        model = keras.Sequential([base, head])
    else:
        classifier = keras.layers.Dense(n_classes, activation="softmax", name="classifier")
        model = keras.Sequential([base, classifier])
    model(np.zeros((1, IMG_SIZE, IMG_SIZE, 3), np.float32))  # build
    classifier.set_weights([kernel, bias])
    model.compile(loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


def colour_classifier():
    """An image classifier on the mean colour, compiled as retrain.py saves the full model."""
    import keras

    model = keras.Sequential([keras.Input((IMG_SIZE, IMG_SIZE, 3)),
                              keras.layers.GlobalAveragePooling2D(),
                              keras.layers.Dense(3, name="classifier"), keras.layers.Softmax()])
    model.layers[1].set_weights([20 * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)])
    model.compile(loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


# ---- (i) ----------------------------------------------------------------------------------

def bottleneck_pairs(folder, batch_size):
    """get_bottleneck_dataset(tiny_base(), folder) with batch_size images per forward pass."""
    from problem_2.probes_p2 import bottleneck_pairs as pairs
    return pairs(folder, batch_size=batch_size)


# ---- (ii), (iii): retrain() on a synthetic bottleneck set ---------------------------------

def head_facts(model, x):
    """The classifier layer's facts and the model's output on x."""
    import keras

    classifier = find_classifier(model)
    if classifier is None:
        return {"found": False}
    return {"found": True, "type": type(classifier).__name__,
            "is_dense": isinstance(classifier, keras.layers.Dense),
            "params": classifier.count_params(), "model_params": model.count_params(),
            "trainable_params": int(sum(np.prod(v.shape) for v in model.trainable_weights)),
            "weights": classifier.get_weights(), "out": model(x)}


def retrained_head(folder, x, y, steps, train):
    """retrain() up to its fit_classifier (training `steps` steps where train): the
    classifier's facts and the model's output on x."""
    seen, _ = run_retrain(runtime.module("retrain"), folder, x, y, steps, stop_after_fit=True,
                          train=train)
    return head_facts(seen["retrain_model"], x)


def loss_and_metric(folder, x, y, kernel, xb, yb):
    """retrain()'s model with classifier weights (kernel, 0): its classifier's facts, its
    output on xb and its loss applied to that output (as plain numbers)."""
    import keras
    import tensorflow as tf

    seen, _ = run_retrain(runtime.module("retrain"), folder, x, y, 1, stop_after_fit=True,
                          train=False)
    model = seen["retrain_model"]
    classifier = find_classifier(model)
    if classifier is None:
        return {"found": False}
    classifier.set_weights([kernel, np.zeros(kernel.shape[1], np.float32)])
    facts = head_facts(model, xb)
    out = np.asarray(facts["out"], np.float32)
    loss_fn = keras.losses.get(seen["loss"]) if isinstance(seen["loss"], str) else seen["loss"]
    facts["loss"] = loss_fn(tf.constant(yb), tf.constant(out, tf.float32))
    _LAST["model"], _LAST["seen"] = model, seen  # for evaluate_metric, the test's next call
    return facts


_LAST = {}


def evaluate_metric(xb, yb):
    """The metric of model.evaluate on (xb, yb), on the model of the last loss_and_metric call,
    compiled as the given fit_classifier compiles it (a string is resolved there)."""
    import keras

    model, seen = _LAST.pop("model"), _LAST.pop("seen")
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=0.01), loss=seen["loss"],
                  metrics=[seen["metric"]])
    result = model.evaluate(xb, yb, batch_size=len(xb), verbose=0, return_dict=True)
    return {str(k): np.asarray(v, np.float64) for k, v in result.items()}


def saved_full_model(folder, x, y, whole=False, images=None):
    """retrain() to its end (without training) in folder: it saves folder/trained_models/
    trained.keras (the test loads it). Returns the base's name and weight sum, the trained
    classifier's weights, and with images the classifier model's output on base(images)."""
    retrain = runtime.module("retrain", whole=whole)
    seen, base = run_retrain(retrain, folder, x, y, 1, stop_after_fit=False, train=False)
    classifier = find_classifier(seen["retrain_model"])
    out = {"base_name": base.name, "base_sum": weight_sum(base),
           "weights": None if classifier is None else classifier.get_weights()}
    if images is not None:
        out["own"] = seen["retrain_model"](base(images))
    return out


# ---- (vi) -----------------------------------------------------------------------------------

def classify_colour_folder(folder):
    """classify(colour_classifier(), folder); what it printed is the worker's w.printed."""
    runtime.module("classify").classify(colour_classifier(), str(folder))


# ---- (vii), (x), (xii): detect.py on a full model of the students' layouts ----------------------

def brute_force(path, kernel, bias, nH, nW, base="tiny", layout=0):
    model = full_model(make_base(base), kernel, bias, LAYOUTS[layout])
    return runtime.module("detect").compute_brute_force_classification(model, str(path), nH, nW)


def conv_regions(path, kernel, bias, base="tiny", layout=0):
    model = full_model(make_base(base), kernel, bias, LAYOUTS[layout])
    return runtime.module("detect").compute_convolutional_KxK_classification(model, str(path))


def inception_conv_regions(path, seed, kernel, bias):
    """conv regions on Inception-v3 (random weights, the test's: drawn from the same seed)."""
    import keras

    keras.utils.set_random_seed(seed)
    base = keras.applications.InceptionV3(input_shape=(IMG_SIZE, IMG_SIZE, 3), include_top=False,
                                          pooling="avg", weights=None)
    model = full_model(base, kernel, bias, LAYOUTS[0])
    return runtime.module("detect").compute_convolutional_KxK_classification(model, str(path))


def saliency(path, workdir, kernel, bias, seed=0, layout=0):
    """compute_and_plot_saliency run from workdir (its plot goes to workdir/../plots/):
    (M, top_class) and the stand-in's weight sum."""
    base = tiny_base(seed=seed)
    model = full_model(base, kernel, bias, LAYOUTS[layout])
    detect = runtime.module("detect")
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        M, top_class = detect.compute_and_plot_saliency(model, str(path))
    finally:
        os.chdir(cwd)
    return {"M": M, "top_class": top_class, "base_sum": weight_sum(base)}
