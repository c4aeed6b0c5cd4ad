"""Self-checks of Problem 2 for students (shipped): outcomes only, no solutions.

    pytest tests/problem_2

Small stand-in networks (tests/problem_2/p2_support.py) replace Inception-v3, so these
run in seconds and need no download. The grading suite checks more than this.
"""
import re

import numpy as np
import pytest

from kit import load
from problem_2.p2_support import (IMG_SIZE, RED, is_probability, make_class_folders, noise_image,
                                  tiny_base, write_image)

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")


def mean_colour_classifier():
    """An image classifier (not the homework's model): class = the strongest colour channel."""
    model = keras.Sequential([keras.Input((IMG_SIZE, IMG_SIZE, 3)),
                              keras.layers.GlobalAveragePooling2D(),
                              keras.layers.Dense(3), keras.layers.Softmax()])
    model.layers[1].set_weights([10 * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)])
    # Compiled, as retrain.py saves the full model: classify may call model.evaluate.
    model.compile(loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


@pytest.mark.part("2.i", points=1)
def test_bottleneck_dataset_has_one_vector_and_label_per_image(tmp_path):
    retrain = load(2, "retrain")
    make_class_folders(tmp_path, per_class=(2, 1, 2))
    ds, n = retrain.get_bottleneck_dataset(tiny_base(filters=5), str(tmp_path), IMG_SIZE)
    assert int(n) == 5, "count: the number of images"
    pairs = list(ds.as_numpy_iterator())
    assert len(pairs) == 5
    assert np.reshape(pairs[0][0], -1).shape == (5,), "bottleneck vectors: the base's outputs"
    labels = [int(np.argmax(p[1])) for p in pairs]
    assert labels == [0, 0, 1, 2, 2], "one-hot labels in the order of LABELS (cat, dog, neg)"


@pytest.mark.part("2.vi", points=1)
def test_classify_prints_count_and_accuracy(tmp_path, capsys):
    classify = load(2, "classify")
    for label, colour in [("cat", RED), ("dog", RED), ("neg", (0, 0, 255))]:
        write_image(tmp_path / label / f"{label}_00.jpg", noise_image(50, 60, base=colour))
    classify.classify(mean_colour_classifier(), str(tmp_path))
    out = capsys.readouterr().out
    assert "Evaluated on 3 samples." in out
    assert re.search(r"Accuracy: 6[67](\.\d+)?%", out), "2 of 3 images are right"
    assert "dog_00.jpg" in out and "cat_00.jpg" not in out, "print the misclassified image"


@pytest.mark.part("2.vii", points=1)
def test_brute_force_gives_probabilities_per_window(tmp_path):
    detect = load(2, "detect")
    path = write_image(tmp_path / "img.jpg", noise_image(90, 150))
    out = np.asarray(detect.compute_brute_force_classification(mean_colour_classifier(),
                                                               str(path), 3, 5))
    assert out.shape == (3, 5, 3), "shape (nH, nW, 3)"
    assert is_probability(out), "class probabilities for each window"
