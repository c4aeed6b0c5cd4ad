"""Test helpers for Problem 1, shared by the self-checks, the grading tests and the sweep.

    from problem_1.p1_support import toy_data, printed_epochs
"""
import re

import numpy as np

# The line svm() prints per epoch (given code).
EPOCH_RE = re.compile(r"Epoch (\d+), Loss: ([-\d.naninf]+), Accuracy: ([\d.]+)%, "
                      r"Val Loss: ([-\d.naninf]+), Val Accuracy: ([\d.]+)%")


# The linear set moved off the origin by +-s (1, 1), s in this range: both blobs then lie on
# one side of every line through the origin, so only a trained b separates them.
OFF_ORIGIN_SHIFT = (1.2, 1.5)


def moved(data: dict, shift: float) -> dict:
    """svm()'s data dict with every point moved by (shift, shift)."""
    return {k: v + shift if k.startswith("x_") else v for k, v in data.items()}


def toy_data(generate, n_train, n_eval, n_pred, seed, name):
    """svm()'s data dict of a toy data set drawn by `generate` (utils' generators draw from
    numpy's global state, seeded here with `seed`), and y_true, the labels of x_pred (which the
    dict leaves out)."""
    np.random.seed(seed)
    x_train, y_train = generate(n_train)
    x_eval, y_eval = generate(n_eval)
    x_pred, y_true = generate(n_pred)
    return {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
            "x_pred": x_pred, "name": name}, y_true


def printed_epochs(printed, epochs):
    """(epoch, loss, accuracy, val loss, val accuracy) of each epoch line svm() printed; fails
    unless there is one line per epoch."""
    lines = [tuple(map(float, m.groups())) for m in EPOCH_RE.finditer(printed)]
    assert len(lines) == epochs, f"expected one 'Epoch ...' line per epoch ({epochs}), got {len(lines)}"
    return lines


def hog_mismatch(x, expected, strict):
    """None when the descriptors x are those expected: within `strict` everywhere, or, for images
    scaled before HOG (which HOG's normalisation undoes up to the rounding of channel ties),
    within bars_p1.HOG_SCALE_FREE_MEAN_TOL on average per image; else the largest difference."""
    from problem_1 import bars_p1
    diff = np.abs(np.asarray(x, np.float64) - expected)
    if diff.max() < strict or diff.mean(axis=1).max() < bars_p1.HOG_SCALE_FREE_MEAN_TOL:
        return None
    return float(diff.max())
