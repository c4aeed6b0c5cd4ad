"""Probes of Problem 2's self-checks: each calls your code for one check (see tests/kit.py).

Each builds its stand-in network here (from p2_support.py), calls the submission and returns
the raw values; the checks are in test_p2_selfcheck.py.
"""
import numpy as np

import kit
from problem_2.p2_support import BOTTLENECK, IMG_SIZE, tiny_base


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


def weight_sum(model):
    """Sum of |weights|: the test checks that its stand-in and the probe's are the same."""
    return float(sum(np.abs(np.asarray(w, np.float64)).sum() for w in model.get_weights()))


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
