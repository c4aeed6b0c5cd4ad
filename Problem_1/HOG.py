"""Histogram of Oriented Gradients (HOG) features in TensorFlow (given code: nothing to fill in).

    cell_hogs, descriptor = tf_histogram_of_oriented_gradients(images)   # (N,16,8,9), (N,1152)
    descriptor = hog_descriptor(images)
    plot_cell_hogs(cell_hogs[0])                                         # glyphs over plt.imshow(img)

Conventions (the same as skimage.feature.hog, which the tests compare against):
- Images are RGB, rows x columns; x is the horizontal (column) axis, y the vertical (row) axis,
  pointing down the image as row indices do. Per channel, gx = x_kernel correlated along each
  row and gy = y_kernel correlated along each column; with [-1, 0, 1]:
  gx[r, c] = I[r, c+1] - I[r, c-1] and gy[r, c] = I[r+1, c] - I[r-1, c].
- No padding: where a kernel would reach outside the image (the one-pixel border for a 3-tap
  kernel) its derivative is 0, so the border gets no false edges (zero padding made strong
  ones there). gx is 0 on the first and last column, gy on the first and last row.
- Each pixel keeps the gradient of its channel of largest magnitude (the first one on ties).
- Orientation: theta = atan2(gy, gx) modulo pi, unsigned, in [0, pi). With y pointing down, 0
  is a horizontal gradient (a vertical edge) and pi/2 a vertical one (a horizontal edge).
- n_angle_bins bins of width w = pi / n_angle_bins; bin k spans [k w, (k+1) w) and is centred at
  (k + 1/2) w (for 9 bins: 10, 30, ..., 170 degrees).
  Default (interpolated) binning: a pixel's magnitude is split linearly between the two bins
  whose centres are nearest to theta, wrapping around at 0 = pi: with t = theta / w - 1/2,
  bin floor(t) gets (1 - frac(t)) and bin floor(t) + 1 gets frac(t) (bin indices modulo
  n_angle_bins); e.g. 90 deg goes wholly to bin 4, 0 deg half to bin 0 and half to bin 8.
  hard_binning=True: the whole magnitude goes to the bin containing theta (as skimage does).
- Cells of pixels_in_cell x pixels_in_cell pixels; a cell's histogram sums its pixels' votes.
- Blocks of cells_in_block x cells_in_block cells, every block position (stride one cell),
  each block's histograms concatenated (block row, block column, bin) and L2-normalised
  (an all-zero block stays 0). The descriptor is the blocks flattened per image: a 128x64
  image with 8x8 cells has 16x8 cells and, with 1x1 blocks, 16*8*9 = 1152 features.
All arithmetic is float32. A batch is processed as a whole: one call for the whole data set is
much faster than a loop over images.
"""
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before TensorFlow is imported: quiet start-up
# TF 2.21 also prints oneDNN / CPU-feature notices while it loads, whatever the log level
# (TF_ENABLE_ONEDNN_OPTS=0 would hide them, but oneDNN makes convolutions 1.3-1.9x faster
# on x86 CPUs): hide stderr for the import alone; an import error still raises as usual.
_stderr = os.dup(2)
with open(os.devnull, "w") as _null:
    os.dup2(_null.fileno(), 2)
    try:
        import tensorflow as tf
    finally:
        os.dup2(_stderr, 2)
        os.close(_stderr)

import numpy as np

# Big batches run XLA-compiled: XLA fuses the elementwise work and the one-hot votes into a few
# loops, several times faster and leaner. It compiles anew for every image shape, though, which
# costs more than it saves on a few images: those (and all images with USE_XLA = False, or where
# XLA fails) run as plain TensorFlow, which gives the same numbers.
USE_XLA = True
XLA_MIN_PIXELS = 1 << 19  # about 64 images of 128x64


def tf_histogram_of_oriented_gradients(img_raw, x_kernel=[-1.0, 0.0, 1.0], y_kernel=[-1.0, 0.0, 1.0],
                                       pixels_in_cell=8, cells_in_block=1, n_angle_bins=9,
                                       hard_binning=False):
    """HOG of one image (H, W, 3) or a batch (N, H, W, 3): RGB, uint8 or float.

    x_kernel, y_kernel: odd-length 1-D derivative kernels (lists, arrays or tensors).
    hard_binning: give each pixel's whole magnitude to one bin instead of splitting it.
    Returns (cell_hogs, hog_descriptor) as float32 tensors of shapes
    (N, H/p, W/p, n_angle_bins) and (N, n_blocks_rows * n_blocks_cols * b * b * n_angle_bins),
    with p = pixels_in_cell and b = cells_in_block; a single image gives N = 1.
    See the module docstring for the exact conventions.
    """
    p, b, n = (_positive_int(v, name) for v, name in ((pixels_in_cell, "pixels_in_cell"),
                                                       (cells_in_block, "cells_in_block"),
                                                       (n_angle_bins, "n_angle_bins")))
    images = _image_batch(img_raw, p, b)
    kx = _kernel(x_kernel, "x_kernel", images.shape[2])
    ky = _kernel(y_kernel, "y_kernel", images.shape[1])
    count, height, width = images.shape[0], images.shape[1], images.shape[2]
    if count == 0:
        blocks = (height // p - b + 1) * (width // p - b + 1)
        return tf.zeros([0, height // p, width // p, n]), tf.zeros([0, blocks * b * b * n])
    # Chunks bound the memory used (plain TensorFlow stores more than XLA).
    chunk = 1024 if USE_XLA and count * height * width >= XLA_MIN_PIXELS else 128
    outputs = [_hog_chunk(images[i:i + chunk], kx, ky, p, b, n, bool(hard_binning))
               for i in range(0, count, chunk)]
    if len(outputs) == 1:
        return outputs[0]
    return tuple(tf.concat(parts, axis=0) for parts in zip(*outputs))


def hog_descriptor(img_raw, x_kernel=[-1.0, 0.0, 1.0], y_kernel=[-1.0, 0.0, 1.0], pixels_in_cell=8,
                   cells_in_block=1, n_angle_bins=9, hard_binning=False):
    """The HOG descriptor alone: (N, n_features) float32 tensor (see tf_histogram_of_oriented_gradients)."""
    return tf_histogram_of_oriented_gradients(img_raw, x_kernel, y_kernel, pixels_in_cell,
                                              cells_in_block, n_angle_bins, hard_binning)[1]


def plot_cell_hogs(cell_hogs, pixels_in_cell=8, n_angle_bins=9, color="yellow", normalize=True, ax=None):
    """Draw each cell's histogram as a star of line glyphs on the current (or given) axes.

    cell_hogs: (rows, cols, n_angle_bins), or (1, rows, cols, n_angle_bins), in the layout of
    tf_histogram_of_oriented_gradients; use it over plt.imshow(image) of the same image.
    The glyph of bin k is drawn across the cell along the edge direction, i.e. perpendicular
    to the bin's gradient orientation (k + 1/2) pi / n_angle_bins, its length proportional to
    the bin's value: relative to the cell's own L2 norm (normalize=True, as the descriptor with
    1x1 blocks sees it) or to the largest value in the image (normalize=False, e.g. for
    SVM-weighted histograms, so that the cells that matter stand out).
    """
    import matplotlib.pyplot as plt  # here, so that HOG features need no matplotlib

    hogs = np.asarray(cell_hogs, dtype=np.float64)
    if hogs.ndim == 4 and hogs.shape[0] == 1:
        hogs = hogs[0]
    if hogs.ndim != 3 or hogs.shape[-1] != n_angle_bins:
        raise ValueError(f"cell_hogs must have shape (rows, cols, {n_angle_bins}) (or a batch of one), "
                         f"got {np.shape(cell_hogs)}")
    if normalize:
        scale = np.linalg.norm(hogs, axis=-1, keepdims=True)
    else:
        scale = np.full((1, 1, 1), hogs.max())
    lengths = np.divide(hogs, scale, out=np.zeros_like(hogs), where=scale > 0)

    theta = (np.arange(n_angle_bins) + 0.5) * np.pi / n_angle_bins
    # In image coordinates (x right, y down) a gradient at theta points along (cos, sin);
    # its edge runs along (-sin, cos).
    half = lengths * (0.4 * pixels_in_cell)                    # (rows, cols, bins), <= 0.4 cell
    dx, dy = -np.sin(theta) * half, np.cos(theta) * half
    rows, cols = hogs.shape[:2]
    # Centre of cell (r, c) in imshow's pixel coordinates (pixel centres at integers).
    yc = (pixels_in_cell * (np.arange(rows) + 0.5) - 0.5)[:, None, None]
    xc = (pixels_in_cell * (np.arange(cols) + 0.5) - 0.5)[None, :, None]
    nan = np.full(half.shape, np.nan)
    # One polyline with NaN breaks: a single artist draws all glyphs quickly.
    xs = np.stack([xc - dx, xc + dx, nan], axis=-1).ravel()
    ys = np.stack([yc - dy, yc + dy, nan], axis=-1).ravel()
    ax = plt.gca() if ax is None else ax
    return ax.plot(xs, ys, color=color, linewidth=1)


# ----------------------------------------------------------------------------------------------
# Implementation: gradients, then atan2, then histograms and blocks. atan2 runs as a plain
# TensorFlow op between the two XLA-compiled parts: XLA's CPU atan2 is ~10x slower than TF's.

def _positive_int(value, name):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _image_batch(img_raw, pixels_in_cell, cells_in_block):
    """The images as an (N, H, W, C) tensor, after checking what HOG needs of them."""
    if tf.is_tensor(img_raw) or isinstance(img_raw, tf.Variable):
        images = tf.convert_to_tensor(img_raw)
        dtype = np.dtype(images.dtype.as_numpy_dtype) if images.dtype.is_numpy_compatible else None
    else:
        images = np.asarray(img_raw)
        dtype = images.dtype
    if dtype is None or dtype.kind not in "uif":
        raise ValueError(f"images must be uint8 (or another integer type) or float, got dtype "
                         f"{getattr(images, 'dtype', None)}")
    shape = tuple(images.shape)
    if len(shape) not in (3, 4):
        raise ValueError(f"expected one image (H, W, 3) or a batch (N, H, W, 3), got shape {shape}")
    if len(shape) == 3:
        images, shape = images[None], (1,) + shape
    height, width, channels = shape[1:]
    if channels not in (1, 3):
        raise ValueError(f"expected RGB images with 3 channels (or 1 for grey) in the last axis, got "
                         f"shape {shape}" + (" (drop alpha: img[..., :3])" if channels == 4 else ""))
    p, b = pixels_in_cell, cells_in_block
    if height % p or width % p:
        raise ValueError(f"image size {height}x{width} is not divisible by pixels_in_cell={p}: "
                         f"crop or resize it to a multiple of {p}")
    if height // p < b or width // p < b:
        raise ValueError(f"image size {height}x{width} holds fewer than cells_in_block={b} cells "
                         f"of {p}x{p} pixels along one side")
    return tf.convert_to_tensor(images)


def _kernel(kernel, name, image_size):
    """A 1-D derivative kernel as a float32 tensor (a tf.Variable kernel stays differentiable)."""
    k = tf.cast(tf.convert_to_tensor(kernel), tf.float32)
    if k.shape.rank != 1 or k.shape[0] % 2 == 0:
        raise ValueError(f"{name} must be 1-D with an odd number of taps (e.g. [-1, 0, 1]), got "
                         f"shape {tuple(k.shape)}")
    if k.shape[0] > image_size:
        raise ValueError(f"{name} has {k.shape[0]} taps, more than the image size {image_size}")
    return k


def _derivative(img, kernel, axis):
    """Correlate kernel along axis; 0 where the kernel would reach outside the image."""
    taps, size = kernel.shape[0], img.shape[axis]
    window = [slice(None)] * 4
    total = 0.0
    for k in range(taps):
        window[axis] = slice(k, size - taps + 1 + k)
        total += kernel[k] * img[tuple(window)]
    pad = [[0, 0]] * 4
    pad[axis] = [taps // 2, taps // 2]
    return tf.pad(total, pad)


def _dominant_gradient(img, x_kernel, y_kernel):
    """Per pixel: squared magnitude, gx and gy of the channel with the largest gradient."""
    img = tf.cast(img, tf.float32)
    gx = _derivative(img, x_kernel, axis=2)
    gy = _derivative(img, y_kernel, axis=1)
    mag2 = gx * gx + gy * gy
    best, best_gx, best_gy = mag2[..., 0], gx[..., 0], gy[..., 0]
    for c in range(1, img.shape[-1]):
        # strictly larger: the first channel wins ties, as numpy's argmax (and skimage) decide
        better = mag2[..., c] > best
        best = tf.where(better, mag2[..., c], best)
        best_gx = tf.where(better, gx[..., c], best_gx)
        best_gy = tf.where(better, gy[..., c], best_gy)
    return best, best_gx, best_gy


def _cell_histograms(mag2, angle, pixels_in_cell, n_angle_bins, hard_binning):
    """Orientation histograms of the cells, (N, H/p, W/p, n_angle_bins)."""
    p, n = pixels_in_cell, n_angle_bins
    magnitude = tf.sqrt(mag2)
    theta = tf.math.floormod(angle, np.pi)                       # unsigned: [0, pi)
    if hard_binning:
        bins = tf.minimum(tf.cast(tf.floor(theta * (n / np.pi)), tf.int32), n - 1)  # float round-off at pi
        votes = tf.one_hot(bins, n) * magnitude[..., None]
    else:
        t = theta * (n / np.pi) - 0.5                            # bin centres at integers t = k
        lower = tf.floor(t)
        upper_weight = t - lower
        lower = tf.cast(lower, tf.int32) % n                     # t < 0 wraps to the last bin
        votes = (tf.one_hot(lower, n) * ((1.0 - upper_weight) * magnitude)[..., None]
                 + tf.one_hot((lower + 1) % n, n) * (upper_weight * magnitude)[..., None])
    # Under XLA the one-hot votes are fused into this sum: the (N, H, W, n) tensor is never stored.
    rows, cols = magnitude.shape[1] // p, magnitude.shape[2] // p
    votes = tf.reshape(votes, [-1, rows, p, cols, p, n])
    return tf.reduce_sum(votes, axis=[2, 4])


def _normalised_blocks(cell_hogs, cells_in_block):
    """Every b x b block of cells, L2-normalised, flattened per image."""
    b = cells_in_block
    rows, cols = cell_hogs.shape[1] - b + 1, cell_hogs.shape[2] - b + 1
    blocks = tf.stack([cell_hogs[:, i:i + rows, j:j + cols] for i in range(b) for j in range(b)], axis=3)
    blocks = tf.reshape(blocks, [-1, rows, cols, b * b * cell_hogs.shape[-1]])
    return tf.reshape(tf.math.l2_normalize(blocks, axis=-1), [tf.shape(blocks)[0], -1])


_gradient_xla = tf.function(_dominant_gradient, jit_compile=True)
_histogram_xla = tf.function(_cell_histograms, jit_compile=True)


def _hog_chunk(images, x_kernel, y_kernel, pixels_in_cell, cells_in_block, n_angle_bins, hard_binning):
    global USE_XLA
    if USE_XLA and images.shape[0] * images.shape[1] * images.shape[2] >= XLA_MIN_PIXELS:
        try:
            mag2, gx, gy = _gradient_xla(images, x_kernel, y_kernel)
            cell_hogs = _histogram_xla(mag2, tf.atan2(gy, gx), pixels_in_cell, n_angle_bins, hard_binning)
            return cell_hogs, _normalised_blocks(cell_hogs, cells_in_block)
        except (tf.errors.UnimplementedError, tf.errors.InvalidArgumentError, tf.errors.NotFoundError) as exc:
            # Some TensorFlow builds or devices (e.g. plugin GPUs) cannot compile with XLA.
            print(f"HOG.py: XLA unavailable here ({type(exc).__name__}); using plain TensorFlow")
            USE_XLA = False
    mag2, gx, gy = _dominant_gradient(images, x_kernel, y_kernel)
    cell_hogs = _cell_histograms(mag2, tf.atan2(gy, gx), pixels_in_cell, n_angle_bins, hard_binning)
    return cell_hogs, _normalised_blocks(cell_hogs, cells_in_block)
