"""Toy data sets for Problem 1 (given code: you do not need to change anything here)."""
import os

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
