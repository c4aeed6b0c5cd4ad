"""HOG in plain float64 numpy, one pixel vote at a time: the documented rule of HOG.py's
default (interpolated) binning with 1x1 blocks, written independently of it. test_hog.py checks
HOG.py against it; the tests of get_hog_data use it for their expected descriptors (no
TensorFlow in the test process).
"""
import numpy as np


def numpy_cell_hogs(img, n_bins=9, p=8):
    """The documented interpolated HOG cells in float64 numpy, one pixel vote at a time."""
    img = img.astype(np.float64)
    gx, gy = np.zeros_like(img), np.zeros_like(img)
    gx[:, 1:-1] = img[:, 2:] - img[:, :-2]       # x: along a row, zero on the left/right border
    gy[1:-1] = img[2:] - img[:-2]                # y: down a column, zero on the top/bottom border
    magnitude = np.hypot(gx, gy)
    best = magnitude.argmax(axis=-1)[..., None]
    gx, gy = np.take_along_axis(gx, best, -1)[..., 0], np.take_along_axis(gy, best, -1)[..., 0]
    magnitude = np.hypot(gx, gy)
    t = (np.arctan2(gy, gx) % np.pi) / (np.pi / n_bins) - 0.5
    lower = np.floor(t)
    upper_weight = t - lower
    lower = lower.astype(int) % n_bins
    rows, cols = np.indices(magnitude.shape) // p
    cells = np.zeros((img.shape[0] // p, img.shape[1] // p, n_bins))
    np.add.at(cells, (rows, cols, lower), (1 - upper_weight) * magnitude)
    np.add.at(cells, (rows, cols, (lower + 1) % n_bins), upper_weight * magnitude)
    return cells


def numpy_hog_descriptor(images):
    """(N, rows * cols * 9) descriptors of a batch of (H, W, 3) images: each cell's histogram
    divided by its L2 norm."""
    out = []
    for img in images:
        cells = numpy_cell_hogs(img)
        norm = np.linalg.norm(cells, axis=-1, keepdims=True)
        out.append(np.divide(cells, norm, out=np.zeros_like(cells), where=norm > 0).ravel())
    return np.stack(out)
