"""Test helpers for Problem 2: tiny stand-ins for Inception-v3 and synthetic images.

    from problem_2.p2_support import tiny_base, colour_base, write_image

A stand-in base network has Inception-v3's interface and sizes as a submission may rely on
them: input [batch, 299, 299, 3], its last convolution at layers[-2] with output
[batch, 8, 8, 2048] (K = 8, L = 2048, as mixed10), and a GlobalAveragePooling2D last, giving
a 2048-vector per image (the bottleneck). A region that hard-codes 2048 or 8 works on them.
They run in milliseconds: the large layer is a cheap convolution on an 8 x 8 grid.
"""
from pathlib import Path

import numpy as np

IMG_SIZE = 299
K = 8            # regions per side of the last convolution (mixed10 at 299 x 299)
BOTTLENECK = 2048  # channels of the last convolution = size of the bottleneck vector


def tiny_base(filters=BOTTLENECK, seed=0, activation="tanh"):
    """A small random CNN: 299 -> 74 -> 24 -> 8 (K = 8), L = filters channels (2048).

    tanh keeps it smooth, so finite differences of its outputs are accurate; the weights are
    drawn larger than Keras's default and the last biases at random, so that the pooled
    features are of order 0.5 and vary from image to image (by about 0.02), like real ones."""
    import keras

    keras.utils.set_random_seed(seed)
    init = keras.initializers.VarianceScaling(4.0, mode="fan_in", distribution="truncated_normal")
    inputs = keras.Input((IMG_SIZE, IMG_SIZE, 3))
    x = keras.layers.Conv2D(4, 5, strides=4, activation=activation, kernel_initializer=init,
                            name="conv_1")(inputs)
    x = keras.layers.Conv2D(8, 3, strides=3, activation=activation, kernel_initializer=init,
                            name="conv_2")(x)
    # As in Inception-v3: batch normalisation and dropout, so that a model called in training
    # mode (training=True) gives other features than in inference, as the real one does.
    x = keras.layers.BatchNormalization(name="batch_norm")(x)
    x = keras.layers.Dropout(0.5, name="dropout")(x)
    x = keras.layers.Conv2D(filters, 3, strides=3, activation=activation, kernel_initializer=init,
                            bias_initializer=keras.initializers.RandomNormal(stddev=1.0),
                            name="last_conv")(x)
    outputs = keras.layers.GlobalAveragePooling2D(name="avg_pool")(x)
    return keras.Model(inputs, outputs, name="tiny_base")


def colour_base(filters=BOTTLENECK):
    """A CNN whose last convolution gives, in its first 3 of 2048 channels, the mean colour of
    each of 8 x 8 cells of 37 x 37 pixels ([batch, 8, 8, 2048], the other channels 0); pooled,
    the mean colour of the image (normalised, in [-1, 1]) followed by zeros."""
    import keras

    inputs = keras.Input((IMG_SIZE, IMG_SIZE, 3))
    x = keras.layers.AveragePooling2D(37, strides=37, name="cell_means")(inputs)
    conv = keras.layers.Conv2D(filters, 1, use_bias=False, name="last_conv")
    x = conv(x)
    conv.set_weights([np.eye(3, filters, dtype=np.float32)[None, None]])
    outputs = keras.layers.GlobalAveragePooling2D(name="avg_pool")(x)
    return keras.Model(inputs, outputs, name="colour_base")


# Normalised colours (x / 127.5 - 1) that colour_base maps to a clear class with a
# classifier kernel of c * identity: red -> cat, green -> dog, blue -> neg.
RED, GREEN, BLUE, GREY = (255, 0, 0), (0, 255, 0), (0, 0, 255), (128, 128, 128)


def noise_image(height, width, seed=0, base=GREY, spread=20):
    """A uint8 RGB image: a flat colour plus some noise (JPEG-friendly)."""
    rng = np.random.default_rng(seed)
    img = np.asarray(base, np.float64) + rng.normal(0, spread, (height, width, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def smooth_image(height, width, seed=0):
    """A uint8 RGB image of smooth random blobs (survives JPEG compression well)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width] / max(height, width)
    img = np.zeros((height, width, 3))
    for c in range(3):
        for _ in range(3):
            fy, fx, phase = rng.uniform(1, 4), rng.uniform(1, 4), rng.uniform(0, 2 * np.pi)
            img[..., c] += np.sin(2 * np.pi * (fy * yy + fx * xx) + phase)
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


def write_image(path, array, fmt=None, mode=None, quality=95):
    """Save a uint8 array as an image file (format from the suffix unless fmt is given);
    mode converts it first, e.g. "L", "RGBA" or "CMYK"."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = Image.fromarray(np.asarray(array, np.uint8))
    if mode:
        img = img.convert(mode)
    fmt = fmt or {".jpg": "JPEG", ".jpeg": "JPEG", ".png": "PNG", ".bmp": "BMP",
                  ".gif": "GIF"}[path.suffix.lower()]
    kwargs = {"quality": quality} if fmt == "JPEG" else {}
    img.save(path, fmt, **kwargs)
    return path


def make_class_folders(root, per_class=(2, 3, 1), size=(IMG_SIZE, IMG_SIZE), seed=0,
                       labels=("cat", "dog", "neg")):
    """root/<label>/<label>_<k>.jpg with smooth random images; returns {label: [paths]}."""
    root = Path(root)
    out = {}
    for index, (label, n) in enumerate(zip(labels, per_class)):
        out[label] = [write_image(root / label / f"{label}_{k:02d}.jpg",
                                  smooth_image(*size, seed=seed + 100 * index + k))
                      for k in range(n)]
    return out


def read_normalised(path, size=IMG_SIZE):
    """Independent reading of an image file: TensorFlow's JPEG/PNG decoder, bilinear resize,
    then x / 127.5 - 1 (the input convention of Inception-v3)."""
    import tensorflow as tf

    img = tf.io.decode_image(tf.io.read_file(str(path)), channels=3, expand_animations=False)
    img = np.asarray(img, np.float32)
    if img.shape[:2] != (size, size):
        img = tf.image.resize(img, (size, size)).numpy()
    return img / 127.5 - 1.0


def windows_differ(out, atol=1e-6):
    """Whether the entries of a (nH, nW, classes) array are not all the same (on an image whose
    windows differ, classified windows differ; a constant answer does not)."""
    flat = np.asarray(out, np.float64).reshape(-1, np.shape(out)[-1])
    return bool(np.ptp(flat, axis=0).max() > atol)


def is_probability(a, atol=1e-4):
    """Non-negative entries that sum to 1 along the last axis."""
    a = np.asarray(a, np.float64)
    return bool(np.all(a >= -atol) and np.allclose(a.sum(axis=-1), 1.0, atol=atol))


def as_log_scores(out):
    """Class scores as logits: probabilities become log-probabilities (the logits up to a
    constant per row); anything else is taken as logits already."""
    out = np.asarray(out, np.float64)
    return np.log(np.clip(out, 1e-30, None)) if is_probability(out) else out


# ---- expected values, computed on the test's side (self-checks and grading tests alike) -----

def weight_sum(model):
    """Sum of |weights|: the test checks that its stand-in and the probe's are the same."""
    return float(sum(np.abs(np.asarray(w, np.float64)).sum() for w in model.get_weights()))


def same_stand_in(got_sum, base):
    """The probe built the same stand-in network as the test (same seed, same weights)."""
    want = weight_sum(base)
    assert abs(got_sum - want) <= 1e-6 * want, (
        f"test setup: the stand-in network {base.name} the probe built differs from the test's "
        f"(weight sums {got_sum:.6g} vs {want:.6g})")


def softmax(z):
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def output_kind(out, logits):
    """'probabilities' if out is softmax(logits), 'logits' if it is the logits, else None."""
    from problem_2 import bars_p2
    if np.allclose(out, softmax(logits), atol=bars_p2.PROBABILITIES_ATOL):
        return "probabilities"
    if np.allclose(out, logits, atol=bars_p2.LOGITS_ATOL):
        return "logits"
    return None


def random_head(n_features=BOTTLENECK, seed=0, scale=1.0):
    """A random classifier (kernel, bias) whose logits on tiny_base's features (of order 0.5)
    spread over a few units for scale 1-2, so that probabilities, windows and gradients differ
    from class to class."""
    rng = np.random.default_rng(seed)
    return (rng.normal(0, scale * 2 / np.sqrt(n_features), (n_features, 3)).astype(np.float32),
            rng.normal(0, 0.1, 3).astype(np.float32))


def colour_head(gain=20.0, n_features=BOTTLENECK):
    """A classifier on colour_base's mean colours (the first 3 features): red -> cat,
    green -> dog, blue -> neg."""
    return gain * np.eye(n_features, 3, dtype=np.float32), np.zeros(3, np.float32)


def pooled_scores(base, path, kernel, bias):
    """The classifier's scores (before the softmax) of the whole image, computed here."""
    features = np.asarray(base.predict_on_batch(read_normalised(path)[None]), np.float64)
    return features[0] @ kernel + bias


def separable_bottlenecks(n_per_class=30, dim=BOTTLENECK, seed=0):
    """Non-negative, bottleneck-like vectors (average-pooled ReLU outputs are): a random
    background with a block of 16 stronger features per class, and their one-hot labels.
    Linearly separable."""
    rng = np.random.default_rng(seed)
    x = np.abs(rng.normal(0, 0.3, (3 * n_per_class, dim)))
    for c in range(3):
        x[c * n_per_class:(c + 1) * n_per_class, 16 * c:16 * (c + 1)] += 1.0
    y = np.repeat(np.eye(3), n_per_class, axis=0)
    return x.astype(np.float32), y.astype(np.float32)


def labelled_batch(rng, n=12):
    """Bottleneck vectors whose classifier scores (kernel 2 * identity on the first 3 features)
    are set by the test: the scores (n x 3), the classes (argmax right for exactly half the
    rows) and the vectors (only the first 3 features non-zero)."""
    scores = rng.normal(0, 2.0, (n, 3))
    top = scores.argmax(1)
    classes = np.where(np.arange(n) < n // 2, top, (top + 1 + np.arange(n) % 2) % 3)
    x = np.zeros((n, BOTTLENECK), np.float32)
    x[:, :3] = scores / 2.0
    return scores, classes, x


def planted_image(height, width, cells, grid, margin=False):
    """A grey image with patches of colour ({(row, column): colour}) filling some cells of a
    grid of windows (less 1/8 of a cell on each side with margin)."""
    img = np.full((height, width, 3), GREY, np.uint8)
    ch, cw = height // grid[0], width // grid[1]
    mh, mw = (ch // 8, cw // 8) if margin else (0, 0)
    for (i, j), colour in cells.items():
        img[i * ch + mh: (i + 1) * ch - mh, j * cw + mw: (j + 1) * cw - mw] = colour
    return img


def far_score(scores, cell, distance=2):
    """The highest of the scores (a grid) of the windows `distance` or more cells away from
    `cell` (in rows or columns)."""
    return max(scores[a, b] for a in range(scores.shape[0]) for b in range(scores.shape[1])
               if max(abs(a - cell[0]), abs(b - cell[1])) >= distance)


def region_offsets(out, pooled):
    """The mean over the K x K regions of the scores `out` (probabilities as log-probabilities)
    and its difference to the pooled image's scores less that difference's mean over the
    classes (zero for a right conv scheme: global average pooling is linear)."""
    mean = as_log_scores(out).reshape(-1, 3).mean(axis=0)
    d = mean - pooled
    return mean, d - d.mean()


def fd_saliency(score, x, pixels, eps):
    """Finite-difference M_ij = max_c |d score / d x_ijc| at the given (i, j) pixels of x (a
    batch of 6 images per pixel: one batch of all would take seconds to allocate)."""
    s = []
    for i, j in pixels:
        batch = []
        for c in range(3):
            for sign in (1, -1):
                xp = x.copy()
                xp[i, j, c] += sign * eps
                batch.append(xp)
        s.append(np.asarray(score(np.stack(batch)), np.float64))
    s = np.stack(s).reshape(len(pixels), 3, 2)
    grad = (s[..., 0] - s[..., 1]) / (2 * eps)
    return np.abs(grad).max(axis=1)


def saliency_rel_error(M, top_class, base, kernel, bias, path, raw, n_pixels=24):
    """Relative difference between M and finite differences of the top class's pre-softmax
    score at n_pixels sampled pixels, after the best positive scale (any scale of the gradient,
    of raw or of normalised pixels, shows the same map); inf for a non-positive scale. Returns
    it with M and the finite differences at those pixels."""
    import tensorflow as tf

    h, w = raw.shape[:2]

    def score_from_input(x):  # pre-softmax score of the top class, from network inputs
        return (np.asarray(base.predict_on_batch(x.astype(np.float32)), np.float64)
                @ kernel + bias)[:, top_class]

    rng = np.random.default_rng(7)
    if M.shape == (h, w):  # gradient with respect to the image's own pixels
        pixels = [(int(a), int(b)) for a, b in zip(rng.integers(0, h, n_pixels),
                                                   rng.integers(0, w, n_pixels))]

        def score(images):
            # resize computes in float32 whatever it is given (float64 only makes it slower)
            x = tf.image.resize((images / 127.5 - 1.0).astype(np.float32), (IMG_SIZE, IMG_SIZE)).numpy()
            return score_from_input(x)

        ref = fd_saliency(score, raw.astype(np.float64), pixels, eps=4.0)
    else:  # gradient with respect to the network input
        pixels = [(int(a), int(b)) for a, b in rng.integers(0, IMG_SIZE, (n_pixels, 2))]
        ref = fd_saliency(score_from_input, read_normalised(path).astype(np.float64), pixels,
                          eps=0.03)
    got = np.array([M[i, j] for i, j in pixels], np.float64)
    s = float(got @ ref) / float(ref @ ref)
    rel = np.linalg.norm(got - s * ref) / np.linalg.norm(s * ref) if s > 0 else np.inf
    return float(rel), got, ref
