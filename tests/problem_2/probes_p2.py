"""Probes of Problem 2's self-checks: each calls your code for one check (see tests/kit.py).

Each builds its stand-in network here (from p2_support.py), calls the submission and returns
the raw values; the checks are in test_p2_selfcheck.py.
"""
import os

import numpy as np

import kit
from problem_2.p2_support import BOTTLENECK, IMG_SIZE, colour_base, tiny_base, weight_sum


def mean_colour_classifier():
    """An image classifier (not the homework's model): class = the strongest colour channel."""
    import keras

    model = keras.Sequential([keras.Input((IMG_SIZE, IMG_SIZE, 3)),
                              keras.layers.GlobalAveragePooling2D(),
                              keras.layers.Dense(3), keras.layers.Softmax()])
    model.layers[1].set_weights([10 * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)])
    # Compiled, as retrain.py saves the full model: classify may call model.evaluate.
    model.compile(loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


def bottleneck_pairs(folder, filters=BOTTLENECK, batch_size=None):
    """get_bottleneck_dataset(tiny_base(filters), folder): its count, its elements as arrays
    and the stand-in's weight sum. batch_size: images per forward pass (several batches)."""
    retrain = kit.module("retrain")
    if batch_size is not None:
        kit.patch(retrain, "BOTTLENECK_BATCH_SIZE", batch_size)
    base = tiny_base(filters=filters)
    ds, n = retrain.get_bottleneck_dataset(base, str(folder), IMG_SIZE)
    return {"n": n, "pairs": list(ds.as_numpy_iterator()), "base_sum": weight_sum(base)}


def classify_colour_folder(folder):
    """classify(mean_colour_classifier(), folder); what it printed is in w.printed."""
    classify = kit.module("classify")
    classify.classify(mean_colour_classifier(), str(folder))


def brute_force_mean_colour(path, nH, nW):
    """compute_brute_force_classification(mean_colour_classifier(), path, nH, nW)."""
    detect = kit.module("detect")
    return detect.compute_brute_force_classification(mean_colour_classifier(), str(path), nH, nW)


# ---- (ii), (iii): retrain() on a bottleneck set of the check's own -------------------------

class _StopAfterFit(Exception):
    pass


def find_classifier(model):
    """The layer named "classifier", in the model or in a model inside it; None if none."""
    import keras

    for layer in model.layers:
        if layer.name == "classifier":
            return layer
        if isinstance(layer, keras.Model):
            found = find_classifier(layer)
            if found is not None:
                return found
    return None


def run_retrain(retrain, folder, x, y, steps, stop_after_fit, train=True):
    """Run retrain() of module `retrain` in `folder` on the bottleneck set (x, y) with
    tiny_base() as the base network; returns what fit_classifier got and the base."""
    import tensorflow as tf

    base = tiny_base()
    seen = {}
    real_fit = retrain.fit_classifier

    def fake_fit(retrain_model, loss, metric, train_batches, steps):
        seen.update(retrain_model=retrain_model, loss=loss, metric=metric)
        if train:
            real_fit(retrain_model, loss, metric, train_batches, steps)
        if stop_after_fit:
            raise _StopAfterFit

    def bottlenecks(model, *args, **kwargs):
        return tf.data.Dataset.from_tensor_slices((x, y)), len(x)

    kit.patch(retrain, "create_base_model", lambda weights=None: base)
    kit.patch(retrain, "get_bottleneck_dataset", bottlenecks)
    if hasattr(retrain, "cached_bottleneck_dataset"):  # the given cache around part (i)
        kit.patch(retrain, "cached_bottleneck_dataset", bottlenecks)
    kit.patch(retrain, "fit_classifier", fake_fit)
    kit.patch(retrain, "write_graph", lambda model, log_dir=None: None)  # not checked
    kit.patch(retrain, "STEPS", steps)
    cwd = os.getcwd()
    os.makedirs(folder, exist_ok=True)
    os.chdir(folder)  # retrain() writes trained_models/ and retrain_logs/ here
    try:
        retrain.retrain("datasets/train", weights=None, steps=steps)
    except _StopAfterFit:
        pass
    finally:
        os.chdir(cwd)
    return seen, base


def _fresh_folder(name):
    """A new folder under the part's own folder (a probe's writable place, here and when graded)."""
    n = sum(1 for _ in kit.workdir().glob(f"{name}-*"))
    return kit.workdir() / f"{name}-{n}"


def classifier_loss_metric(x, y, kernel, xb, yb):
    """retrain()'s classifier model (stopped at fit_classifier, untrained) with its "classifier"
    weights set to (kernel, 0): its output on xb, its loss on that output (plain numbers) and
    the metric of model.evaluate on (xb, yb), compiled as the given fit_classifier compiles it."""
    import keras
    import tensorflow as tf

    seen, _ = run_retrain(kit.module("retrain"), _fresh_folder("retrain"), x, y, 1,
                          stop_after_fit=True, train=False)
    model = seen["retrain_model"]
    classifier = find_classifier(model)
    if classifier is None:
        return {"found": False}
    classifier.set_weights([kernel, np.zeros(kernel.shape[1], np.float32)])
    out = np.asarray(model(xb), np.float32)
    loss_fn = keras.losses.get(seen["loss"]) if isinstance(seen["loss"], str) else seen["loss"]
    loss = loss_fn(tf.constant(yb), tf.constant(out))
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=0.01), loss=seen["loss"],
                  metrics=[seen["metric"]])
    metrics = model.evaluate(xb, yb, batch_size=len(xb), verbose=0, return_dict=True)
    return {"found": True, "params": classifier.count_params(), "out": out, "loss": loss,
            "metrics": {str(k): np.asarray(v, np.float64) for k, v in metrics.items()}}


def saved_full_model(x, y, images, whole=True):
    """retrain() to its end (untrained classifier) on the bottleneck set (x, y): the base's
    weight sum, the "classifier" weights, your classifier model's output on base(images) and
    the output on images of the full model retrain() saved to trained_models/trained.keras.
    whole: your whole retrain.py, your (ii) with your (iii) (when graded, whole=False puts the
    course's (ii) beside your (iii))."""
    import keras

    folder = _fresh_folder("retrain")
    seen, base = run_retrain(kit.module("retrain", whole=whole), folder, x, y, 1,
                             stop_after_fit=False, train=False)
    classifier = find_classifier(seen["retrain_model"])
    saved = folder / "trained_models" / "trained.keras"
    return {"base_sum": weight_sum(base),
            "weights": None if classifier is None else classifier.get_weights(),
            "own": seen["retrain_model"](base(images)),
            "saved": keras.models.load_model(saved)(images) if saved.is_file() else None}


# ---- (vii), (x), (xii): detect.py on a full model Sequential([base, classifier, softmax]) ----

def full_model(base, kernel, bias):
    """Sequential([base, Dense "classifier" with weights (kernel, bias), Softmax]), compiled
    as retrain.py saves it."""
    import keras

    classifier = keras.layers.Dense(kernel.shape[1], name="classifier")
    model = keras.Sequential([base, classifier, keras.layers.Softmax()])
    model(np.zeros((1, IMG_SIZE, IMG_SIZE, 3), np.float32))  # build
    classifier.set_weights([kernel, bias])
    model.compile(loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


def _base(name):
    return colour_base() if name == "colour" else tiny_base()


def brute_force(path, kernel, bias, nH, nW, base="tiny"):
    """compute_brute_force_classification on full_model(base, kernel, bias)."""
    model = full_model(_base(base), kernel, bias)
    return kit.module("detect").compute_brute_force_classification(model, str(path), nH, nW)


def conv_regions(path, kernel, bias, base="tiny"):
    """compute_convolutional_KxK_classification on full_model(base, kernel, bias)."""
    model = full_model(_base(base), kernel, bias)
    return kit.module("detect").compute_convolutional_KxK_classification(model, str(path))


def saliency(path, kernel, bias):
    """compute_and_plot_saliency on full_model(tiny_base(), kernel, bias), run from a fresh
    Problem_2/ folder (its plot goes to ../plots/saliency.png): M, top_class, the base's
    weight sum and whether the plot was written."""
    base = tiny_base()
    model = full_model(base, kernel, bias)
    folder = _fresh_folder("saliency") / "Problem_2"
    folder.mkdir(parents=True)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        M, top_class = kit.module("detect").compute_and_plot_saliency(model, str(path))
    finally:
        os.chdir(cwd)
    return {"M": M, "top_class": top_class, "base_sum": weight_sum(base),
            "plot": (folder.parent / "plots" / "saliency.png").is_file()}
