"""Self-checks of Problem 2 for students (shipped): outcomes only, no solutions.

    pytest tests/problem_2

Small stand-in networks (tests/problem_2/p2_support.py) replace Inception-v3, so these
run in seconds and need no download. The grading suite checks more than this. The probes that
call your code (tests/problem_2/probes_p2.py) build the networks.
"""
import re

import numpy as np
import pytest

import kit
from kit import explain
from problem_2 import probes_p2
from problem_2.p2_support import RED, is_probability, make_class_folders, noise_image, write_image

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")


@pytest.mark.part("2.i", points=1)
def test_bottleneck_dataset_has_one_vector_and_label_per_image():
    with explain("Problem 2 (i): get_bottleneck_dataset must return a data set of (bottleneck "
                 "vector, one-hot label) pairs, one per image, and the number of images."):
        w = kit.part("2.i")
        folder = w.new_dir("train")
        make_class_folders(folder, per_class=(2, 1, 2))
        got = w.call(probes_p2.bottleneck_pairs, folder, filters=5)
        assert int(got["n"]) == 5, "count: the number of images"
        pairs = got["pairs"]
        assert len(pairs) == 5
        assert np.reshape(pairs[0][0], -1).shape == (5,), "bottleneck vectors: the base's outputs"
        labels = [int(np.argmax(p[1])) for p in pairs]
        assert labels == [0, 0, 1, 2, 2], "one-hot labels in the order of LABELS (cat, dog, neg)"


@pytest.mark.part("2.vi", points=1)
def test_classify_prints_count_and_accuracy():
    with explain("Problem 2 (vi): classify must print the filename of each misclassified test "
                 "image, and compute the number of images and the accuracy the given code prints."):
        w = kit.part("2.vi")
        folder = w.new_dir("test")
        for label, colour in [("cat", RED), ("dog", RED), ("neg", (0, 0, 255))]:
            write_image(folder / label / f"{label}_00.jpg", noise_image(50, 60, base=colour))
        w.call(probes_p2.classify_colour_folder, folder)
        out = w.printed
        assert "Evaluated on 3 samples." in out
        assert re.search(r"Accuracy: 6[67](\.\d+)?%", out), "2 of 3 images are right"
        assert "dog_00.jpg" in out and "cat_00.jpg" not in out, "print the misclassified image"


@pytest.mark.part("2.vii", points=1)
def test_brute_force_gives_probabilities_per_window():
    with explain("Problem 2 (vii): compute_brute_force_classification must return an (nH, nW, 3) "
                 "array of class probabilities, one entry per window of an nH x nW grid."):
        w = kit.part("2.vii")
        path = write_image(w.new_dir("image") / "img.jpg", noise_image(90, 150))
        out = np.asarray(w.call(probes_p2.brute_force_mean_colour, path, 3, 5))
        assert out.shape == (3, 5, 3), "shape (nH, nW, 3)"
        assert is_probability(out), "class probabilities for each window"
