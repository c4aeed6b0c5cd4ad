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


def is_probability(a, atol=1e-4):
    """Non-negative entries that sum to 1 along the last axis."""
    a = np.asarray(a, np.float64)
    return bool(np.all(a >= -atol) and np.allclose(a.sum(axis=-1), 1.0, atol=atol))


def as_log_scores(out):
    """Class scores as logits: probabilities become log-probabilities (the logits up to a
    constant per row); anything else is taken as logits already."""
    out = np.asarray(out, np.float64)
    return np.log(np.clip(out, 1e-30, None)) if is_probability(out) else out
