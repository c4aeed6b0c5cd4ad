"""Tests of Problem 1's given HOG.py against scikit-image, a plain numpy HOG and synthetic edges.

skimage.feature.hog(img, orientations=9, pixels_per_cell=(8, 8), cells_per_block=(b, b),
block_norm='L2', channel_axis=-1) is HOG.py with hard_binning=True (zero gradient on the
one-pixel border, the channel of largest gradient, bins [k pi/9, (k+1) pi/9)): they must agree
to float32 round-off. The default, interpolated binning splits each vote between the two
nearest bin centres (k + 1/2) pi/9; it is checked exactly against a plain numpy version of
that rule, and against skimage within the tolerance documented in
test_interpolated_binning_stays_close_to_skimage.
"""
import numpy as np
import pytest
from skimage.feature import hog as skimage_hog

from kit import load, shared_dataset
from problem_1.hog_numpy import numpy_cell_hogs

HOG = load(1, "HOG")


def natural_images(n, height=128, width=64, seed=0):
    """uint8 RGB images with smooth structure in every orientation, plus pixel noise."""
    rng = np.random.default_rng(seed)
    r, c = np.mgrid[0:height, 0:width].astype(np.float64)
    images = np.empty((n, height, width, 3))
    for i in range(n):
        for ch in range(3):
            field = np.zeros((height, width))
            for _ in range(6):
                angle, freq, phase = rng.uniform(0, np.pi), rng.uniform(0.05, 0.4), rng.uniform(0, 6.3)
                field += rng.uniform(0.3, 1) * np.sin(freq * (c * np.cos(angle) + r * np.sin(angle)) + phase)
            images[i, :, :, ch] = field
    images = 128 + 100 * images / np.abs(images).max() + rng.normal(0, 4, images.shape)
    return np.clip(np.round(images), 0, 255).astype(np.uint8)


def skimage_descriptor(img, cells_in_block=1):
    return skimage_hog(img, orientations=9, pixels_per_cell=(8, 8),
                       cells_per_block=(cells_in_block, cells_in_block), block_norm="L2",
                       channel_axis=-1)


@pytest.fixture(scope="module")
def images():
    return natural_images(6)


def test_shapes_of_a_128x64_image_and_of_a_batch(images):
    cells, descriptor = HOG.tf_histogram_of_oriented_gradients(images[0])
    assert tuple(cells.shape) == (1, 16, 8, 9) and tuple(descriptor.shape) == (1, 1152)
    cells, descriptor = HOG.tf_histogram_of_oriented_gradients(images)
    assert tuple(cells.shape) == (6, 16, 8, 9) and tuple(descriptor.shape) == (6, 1152)
    assert cells.dtype.name == descriptor.dtype.name == "float32"
    np.testing.assert_array_equal(np.asarray(HOG.hog_descriptor(images)), np.asarray(descriptor))


@pytest.mark.parametrize("cells_in_block", [1, 2])
def test_hard_binning_equals_skimage(images, cells_in_block):
    ours = np.asarray(HOG.hog_descriptor(images, cells_in_block=cells_in_block, hard_binning=True))
    expected = np.stack([skimage_descriptor(img, cells_in_block) for img in images])
    assert ours.shape == expected.shape
    # skimage accumulates its cell sums in float32 too: agreement to round-off.
    np.testing.assert_allclose(ours, expected, rtol=0, atol=2e-6)


def test_hard_binning_equals_skimage_on_other_sizes_grey_and_float_images():
    img = natural_images(1, height=48, width=80, seed=3)[0]
    ours = np.asarray(HOG.hog_descriptor(img, hard_binning=True))[0]
    np.testing.assert_allclose(ours, skimage_descriptor(img), rtol=0, atol=2e-6)
    ours16 = np.asarray(HOG.hog_descriptor(img, pixels_in_cell=16, hard_binning=True))[0]
    expected16 = skimage_hog(img, orientations=9, pixels_per_cell=(16, 16), cells_per_block=(1, 1),
                             block_norm="L2", channel_axis=-1)
    np.testing.assert_allclose(ours16, expected16, rtol=0, atol=2e-6)
    # A grey image (one channel) equals skimage's grey-level HOG.
    grey = np.asarray(HOG.hog_descriptor(img[..., 1:2], hard_binning=True))[0]
    expected_grey = skimage_hog(img[..., 1], orientations=9, pixels_per_cell=(8, 8),
                                cells_per_block=(1, 1), block_norm="L2")
    np.testing.assert_allclose(grey, expected_grey, rtol=0, atol=2e-6)
    # Float images: the same pixel values give the same descriptor; scaled to [0, 1] too, up
    # to round-off, which may break a tie between two channels' equal magnitudes differently.
    from_uint8 = np.asarray(HOG.hog_descriptor(img))[0]
    np.testing.assert_array_equal(np.asarray(HOG.hog_descriptor(img.astype(np.float64)))[0], from_uint8)
    scaled = np.asarray(HOG.hog_descriptor(img.astype(np.float32) / 255))[0]
    assert np.mean(np.abs(scaled - from_uint8)) < 1e-3


@pytest.mark.needs_shared
def test_hard_binning_equals_skimage_on_the_real_photographs():
    with np.load(shared_dataset("P1_pedestrians", "pedestrian_dataset.npz")) as data:
        real = np.concatenate([data["test_pos"][:60], data["test_neg"][:60]])
    ours = np.asarray(HOG.hog_descriptor(real, hard_binning=True))
    expected = np.stack([skimage_descriptor(img) for img in real])
    np.testing.assert_allclose(ours, expected, rtol=0, atol=2e-6)


def test_interpolated_binning_equals_the_numpy_rule(images):
    cells, descriptor = HOG.tf_histogram_of_oriented_gradients(images[:3])
    for i, img in enumerate(images[:3]):
        expected = numpy_cell_hogs(img)
        np.testing.assert_allclose(np.asarray(cells[i]), expected, rtol=1e-5, atol=1e-3)
        unit = expected / np.linalg.norm(expected, axis=-1, keepdims=True)
        np.testing.assert_allclose(np.asarray(descriptor[i]), unit.ravel(), rtol=0, atol=1e-5)


def test_interpolated_binning_stays_close_to_skimage(images):
    """Documented tolerance. Interpolation keeps each pixel's whole magnitude in its cell and
    at least half of it in skimage's bin (the rest goes to the neighbouring bin), so
    (a) each cell's total equals the hard-binned one and (b) the descriptors stay aligned:
    cosine similarity >= 0.9 per image (about 0.98 on the real photographs), while single
    entries may differ a lot (a vote at exactly 0 degrees goes half to bin 0, half to bin 8)."""
    soft_cells, soft = HOG.tf_histogram_of_oriented_gradients(images)
    hard_cells, _ = HOG.tf_histogram_of_oriented_gradients(images, hard_binning=True)
    np.testing.assert_allclose(np.sum(soft_cells, -1), np.sum(hard_cells, -1), rtol=1e-5)
    expected = np.stack([skimage_descriptor(img) for img in images])
    soft = np.asarray(soft)
    cosine = np.sum(soft * expected, 1) / np.linalg.norm(soft, axis=1) / np.linalg.norm(expected, axis=1)
    assert cosine.min() >= 0.9, cosine


def edge_image(kind, size=(32, 32), low=30, high=220):
    r, c = np.mgrid[0:size[0], 0:size[1]]
    mask = {"vertical": c >= size[1] // 2 + 3, "horizontal": r >= size[0] // 2 + 3}[kind]
    img = np.where(mask, high, low).astype(np.uint8)
    return np.repeat(img[..., None], 3, axis=-1)


@pytest.mark.parametrize("hard_binning", [True, False])
def test_vertical_edge_has_a_horizontal_gradient(hard_binning):
    # Dark left half, bright right half: gx > 0, gy = 0, orientation 0 degrees.
    cells = np.asarray(HOG.tf_histogram_of_oriented_gradients(edge_image("vertical"),
                                                             hard_binning=hard_binning)[0][0])
    energy = cells.sum(axis=(0, 1))
    total = 2 * 190 * 32                     # two pixel columns of |gx| = 190, 32 rows
    if hard_binning:
        np.testing.assert_allclose(energy, np.eye(9)[0] * total, rtol=1e-6)
    else:                                    # 0 degrees lies half-way between bins 8 and 0
        np.testing.assert_allclose(energy, (np.eye(9)[0] + np.eye(9)[8]) * total / 2, rtol=1e-6)
    # Only the cells holding the edge (columns 18 and 19: cell column 2) see it.
    np.testing.assert_array_equal(np.flatnonzero(cells.sum(axis=(0, 2))), [2])


@pytest.mark.parametrize("hard_binning", [True, False])
def test_horizontal_edge_has_a_vertical_gradient(hard_binning):
    # Dark top, bright bottom: gy > 0 (y points down the image), orientation 90 degrees,
    # which is the centre of bin 4 ([80, 100) degrees): all energy in bin 4 either way.
    cells = np.asarray(HOG.tf_histogram_of_oriented_gradients(edge_image("horizontal"),
                                                             hard_binning=hard_binning)[0][0])
    np.testing.assert_allclose(cells.sum(axis=(0, 1)), np.eye(9)[4] * 2 * 190 * 32, rtol=1e-6)
    np.testing.assert_array_equal(np.flatnonzero(cells.sum(axis=(1, 2))), [2])


@pytest.mark.parametrize("sign, expected_bin", [(1, 2), (-1, 6)])
def test_diagonal_gradients_follow_image_axes(sign, expected_bin):
    # I = c + sign * r: gradient (2, 2 sign) -> 45 degrees (bin 2 = [40, 60)) for a ramp
    # increasing to the lower right, 135 degrees (bin 6 = [120, 140)) towards the upper right.
    r, c = np.mgrid[0:24, 0:24]
    img = np.repeat((100 + c + sign * r)[..., None], 3, axis=-1).astype(np.uint8)
    cells = np.asarray(HOG.tf_histogram_of_oriented_gradients(img, hard_binning=True)[0][0])
    # The middle cell touches no border: 64 pixels of magnitude sqrt(8), all in one bin.
    np.testing.assert_allclose(cells[1, 1], np.eye(9)[expected_bin] * 64 * np.sqrt(8), rtol=1e-6)


def test_constant_image_has_no_edges_not_even_on_the_border():
    img = np.full((64, 32, 3), 200, dtype=np.uint8)      # zero padding would make strong edges here
    cells, descriptor = HOG.tf_histogram_of_oriented_gradients(img)
    np.testing.assert_array_equal(np.asarray(cells), 0)
    np.testing.assert_array_equal(np.asarray(descriptor), 0)  # 0, not NaN, for an empty block


def test_a_ramp_has_the_same_orientation_everywhere_including_the_border():
    c = np.mgrid[0:32, 0:32][1]
    img = np.repeat((10 + 5 * c)[..., None], 3, axis=-1).astype(np.uint8)
    cells = np.asarray(HOG.tf_histogram_of_oriented_gradients(img, hard_binning=True)[0][0])
    assert np.all(cells[..., 1:] == 0) and np.all(cells[..., 0] > 0)
    # Interior cells: 64 pixels of |gx| = 10. Border cells lose the border column's vote only.
    np.testing.assert_allclose(cells[:, 1:3, 0], 640)
    np.testing.assert_allclose(cells[:, [0, 3], 0], 560)


def test_a_batch_equals_its_images_one_by_one(images):
    cells, descriptor = HOG.tf_histogram_of_oriented_gradients(images[:4], cells_in_block=2)
    for i in range(4):
        c1, d1 = HOG.tf_histogram_of_oriented_gradients(images[i], cells_in_block=2)
        np.testing.assert_allclose(np.asarray(c1)[0], np.asarray(cells)[i], rtol=1e-6)
        np.testing.assert_allclose(np.asarray(d1)[0], np.asarray(descriptor)[i], rtol=0, atol=1e-6)


def test_xla_and_plain_tensorflow_give_the_same_numbers(images, monkeypatch):
    # Big batches run XLA-compiled, small ones (and any where XLA fails) as plain TensorFlow.
    for hard in (False, True):
        monkeypatch.setattr(HOG, "XLA_MIN_PIXELS", 0)
        xla = HOG.tf_histogram_of_oriented_gradients(images[:2], cells_in_block=2, hard_binning=hard)
        monkeypatch.setattr(HOG, "USE_XLA", False)
        plain = HOG.tf_histogram_of_oriented_gradients(images[:2], cells_in_block=2, hard_binning=hard)
        monkeypatch.undo()
        for a, b in zip(xla, plain):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((128, 64), np.uint8), "expected one image"),
    (np.zeros((1, 1, 128, 64, 3), np.uint8), "expected one image"),
    (np.zeros((128, 64, 4), np.uint8), "3 channels"),
    (np.zeros((2, 128, 64, 2), np.uint8), "3 channels"),
    (np.zeros((130, 64, 3), np.uint8), "not divisible by pixels_in_cell=8"),
    (np.zeros((128, 60, 3), np.uint8), "not divisible by pixels_in_cell=8"),
    (np.zeros((128, 64, 3), bool), "dtype"),
    (np.zeros((128, 64, 3), np.complex64), "dtype"),
    (np.full((128, 64, 3), "a"), "dtype"),
])
def test_bad_images_raise_clear_value_errors(bad, message):
    with pytest.raises(ValueError, match=message):
        HOG.tf_histogram_of_oriented_gradients(bad)


def test_bad_settings_raise_clear_value_errors():
    img = np.zeros((16, 16, 3), np.uint8)
    with pytest.raises(ValueError, match="cells_in_block=3"):
        HOG.hog_descriptor(img, cells_in_block=3)
    for name in ("pixels_in_cell", "cells_in_block", "n_angle_bins"):
        with pytest.raises(ValueError, match=name):
            HOG.hog_descriptor(img, **{name: 0})
    with pytest.raises(ValueError, match="x_kernel"):
        HOG.hog_descriptor(img, x_kernel=[-1.0, 1.0])


def test_plot_cell_hogs_draws_edges_along_the_edge():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cells = np.asarray(HOG.tf_histogram_of_oriented_gradients(edge_image("horizontal"))[0])
    fig, ax = plt.subplots()
    (line,) = HOG.plot_cell_hogs(cells, ax=ax)       # a batch of one is accepted
    x, y = line.get_data()
    x, y = np.asarray(x, float).reshape(-1, 3)[:, :2], np.asarray(y, float).reshape(-1, 3)[:, :2]
    visible = np.abs(x[:, 1] - x[:, 0]) + np.abs(y[:, 1] - y[:, 0]) > 1e-9
    # A horizontal edge: every visible glyph is horizontal and lies on cell row 2 (y 16..23).
    assert visible.any()
    np.testing.assert_allclose(y[visible, 0], y[visible, 1], atol=1e-9)
    assert np.all((y[visible] > 15) & (y[visible] < 24))
    plt.close(fig)
