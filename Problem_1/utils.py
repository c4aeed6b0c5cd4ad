"""Toy data sets and svm_tf.py's plumbing for Problem 1 (given code: you do not need to change
anything here)."""
import os
import re

import numpy as np
from sklearn.datasets import make_circles, make_moons


def generate_data_lin(N):
    """Two Gaussian blobs (std 0.2) centred at (-1, -1) and (1, 1): linearly separable.

    Returns x of shape (N, 2) and labels y in {-1, +1} of shape (N, 1).
    """
    n_pos = N // 2
    x_pos = np.random.normal(loc=1.0, scale=0.2, size=(n_pos, 2))
    x_neg = np.random.normal(loc=-1.0, scale=0.2, size=(N - n_pos, 2))
    x = np.concatenate([x_pos, x_neg], axis=0).astype(np.float32)
    y = np.concatenate([np.ones((n_pos, 1)), -np.ones((N - n_pos, 1))], axis=0).astype(np.float32)
    return x, y


def generate_data_non_lin(N):
    """x ~ N(0, I2), labelled by the sign of a fixed quadratic form plus a little noise.

    label = sign(w . [1, x1, x2, x1^2, x2^2, x1*x2] + 0.02 * noise), w fixed below.
    """
    w = np.array([0.0, 0.01, 0.1, -0.04, 0.09, 0.02])
    x = np.random.normal(size=(N, 2))
    features = np.stack([np.ones(N), x[:, 0], x[:, 1], x[:, 0] ** 2, x[:, 1] ** 2,
                         x[:, 0] * x[:, 1]], axis=1)
    score = features @ w + 0.02 * np.random.normal(size=N)
    y = np.where(score >= 0.0, 1.0, -1.0).reshape(N, 1)
    return x.astype(np.float32), y.astype(np.float32)


def generate_data_basis(P, N):
    """Data sets that need a basis function: P in {'circle', 'inner_circle', 'moons'}.

    'circle': points on the unit circle (random angle, small jitter); label +1 in
    quadrants I and III, -1 in II and IV (an XOR pattern).
    'inner_circle': sklearn's make_circles(factor=0.2, noise=0.1).
    'moons': sklearn's make_moons(noise=0.05).
    """
    if P == "circle":
        angle = np.random.uniform(0.0, 2.0 * np.pi, size=N)
        x = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        x += np.random.normal(scale=0.02, size=x.shape)
        y = np.where(x[:, 0] * x[:, 1] >= 0.0, 1.0, -1.0)
    elif P == "inner_circle":
        x, y = make_circles(n_samples=N, factor=0.2, noise=0.1,
                            random_state=np.random.randint(2**31 - 1))
        y = 2.0 * y - 1.0
    elif P == "moons":
        x, y = make_moons(n_samples=N, noise=0.05, random_state=np.random.randint(2**31 - 1))
        y = 2.0 * y - 1.0
    else:
        raise ValueError(f"unknown basis data set {P!r}: use 'circle', 'inner_circle' or 'moons'")
    return x.astype(np.float32), y.reshape(N, 1).astype(np.float32)


def maybe_makedirs(path_to_create):
    """Create a folder (and its parents) if it does not exist yet."""
    os.makedirs(path_to_create, exist_ok=True)


# ---- svm_tf.py's plumbing: stub messages, the pedestrian data set, plots ----------------------

# The message of a part still to do (the starter kit raises it), e.g. "Problem 1 (ii): implement loss".
STUB_RE = re.compile(r"Problem 1 \((?:ii|vi|viii)\): (?:implement [\w.]+|set \[[^\]]*\] in svm\(\)'s params)")


def stub_error(exc):
    """exc, or where it carries a starter stub's message inside TensorFlow's or Keras's report
    of it, a NotImplementedError with the stub's own line alone."""
    stub = STUB_RE.search(str(exc))
    return NotImplementedError(stub.group(0)) if stub else exc


DATASET_KEYS = ("train_pos", "train_neg", "eval_pos", "eval_neg", "test_pos", "test_neg")


class DataSetNotFound(FileNotFoundError):
    """The pedestrian data set is not where it was looked for."""


class DataSetError(ValueError):
    """The pedestrian data set is unreadable or malformed (not an error in svm_tf.py's code)."""


def read_pedestrian_dataset(path):
    """Read and check the pedestrian data set: six uint8 arrays (n, 128, 64, 3)."""
    if not os.path.isfile(path):
        raise DataSetNotFound(
            f"pedestrian data set not found at '{os.path.abspath(path)}'. Download "
            "pedestrian_dataset.npz from the course's data link and move it into the "
            "Problem_1 folder (or pass --data PATH).")
    try:
        with np.load(path) as f:
            data = {k: f[k] for k in f.files}
    except Exception as exc:
        raise DataSetError(f"'{path}' is not a readable .npz file ({exc}); download it again.") from None
    missing = [k for k in DATASET_KEYS if k not in data]
    if missing:
        raise DataSetError(f"'{path}' lacks the arrays {missing}; expected the keys {list(DATASET_KEYS)}.")
    for k in DATASET_KEYS:
        a = data[k]
        if a.ndim != 4 or a.shape[1:] != (128, 64, 3) or a.dtype != np.uint8 or len(a) == 0:
            raise DataSetError(f"'{path}': {k} has shape {a.shape} and dtype {a.dtype}; expected "
                               "uint8 RGB crops of shape (n, 128, 64, 3) with n > 0.")
    return data


def shown(path):
    """A path as the handout writes it from Problem_1 (../plots/x.png); absolute from far away."""
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive on Windows
        return str(path)
    return str(path) if rel.startswith(os.path.join(os.pardir, os.pardir)) else rel


def toy_data(generate, n_train=5000, n_eval=1000, n_pred=1000):
    """svm()'s data dict from generate(n) -> (x, y), and the true labels of its x_pred."""
    x_train, y_train = generate(n_train)
    x_eval, y_eval = generate(n_eval)
    x_pred, y_true = generate(n_pred)
    return {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
            "x_pred": x_pred}, y_true


def plot_results(x, y_true, y_pred, title, path, line=None):
    """Scatter the points coloured by predicted class, mark the misclassified ones."""
    import matplotlib.pyplot as plt  # svm_tf.py has picked the back end

    y_true, y_pred = np.ravel(y_true), np.ravel(y_pred)
    wrong = y_true != y_pred
    accuracy = 100.0 * np.mean(~wrong)
    fig, ax = plt.subplots(figsize=(6, 6))
    for label, color in ((1, "tab:blue"), (-1, "tab:orange")):
        sel = y_pred == label
        ax.scatter(x[sel, 0], x[sel, 1], s=8, c=color, label=f"predicted {label:+d}")
    ax.scatter(x[wrong, 0], x[wrong, 1], s=30, marker="x", c="red",
               label=f"misclassified ({wrong.sum()})")
    if line is not None:
        slope, intercept = line
        x1 = np.linspace(x[:, 0].min(), x[:, 0].max(), 2)
        ax.plot(x1, slope * x1 + intercept, "k-", label="decision boundary")
        ax.set_ylim(x[:, 1].min() - 0.5, x[:, 1].max() + 0.5)
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_title(f"{title}: accuracy {accuracy:.1f}%")
    ax.legend(loc="best", fontsize=8)
    maybe_makedirs(os.path.dirname(path))
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    print(f"Accuracy: {accuracy:.2f}%  (plot saved to {shown(path)})")
    return accuracy
