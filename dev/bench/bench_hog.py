"""Benchmark: HOG descriptors of 1000 RGB 128x64 images, the kit's HOG.py against the others.

    python dev/bench/bench_hog.py [--images 1000] [--repeat 3]

Side by side in one run: Problem_1/HOG.py (XLA path, and its plain-TensorFlow fallback),
a re-creation of the original starter's TensorFlow HOG (the same ops: SAME-padded depthwise
convolutions, image patches, one-hot votes), skimage.feature.hog and OpenCV's HOGDescriptor,
all with 8x8 cells, 1x1 blocks and 9 bins. Images: the real-photo stand-in
../shared/datasets/P1_pedestrians/pedestrian_dataset.npz when present, else random pixels.
Prints a markdown table (best of --repeat interleaved rounds, after one warm-up call each).
"""
import argparse
import importlib.util
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "datasets" / "P1_pedestrians" / "pedestrian_dataset.npz"
ORIGINAL_MEASURED_S = 3.1  # the original starter's HOG.py on 1000 images, measured on TF 1.x


def load_images(n):
    if DATA.is_file():
        with np.load(DATA) as d:
            images = np.concatenate([d["train_pos"], d["train_neg"], d["eval_pos"], d["eval_neg"]])
        return images[:n], f"real photographs ({DATA.name})"
    return np.random.default_rng(0).integers(0, 256, (n, 128, 64, 3), dtype=np.uint8), "random pixels"


def load_kit_hog():
    spec = importlib.util.spec_from_file_location("kit_HOG", REPO / "Problem_1" / "HOG.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def original_hog(img_raw, pixels_in_cell=8, cells_in_block=1, n_angle_bins=9):
    """The original starter's algorithm, op for op, with its (defective) conventions, on
    today's API (tf.image.extract_patches for the removed tf.extract_image_patches)."""
    import tensorflow as tf
    img = tf.cast(img_raw, tf.float32)
    x_kernel = tf.reshape(tf.constant([-1.0, 0.0, 1.0]), [3, 1, 1, 1])
    y_kernel = tf.reshape(tf.constant([-1.0, 0.0, 1.0]), [1, 3, 1, 1])
    x_grad = tf.nn.depthwise_conv2d(img, tf.tile(x_kernel, [1, 1, 3, 1]), [1, 1, 1, 1], "SAME")
    y_grad = tf.nn.depthwise_conv2d(img, tf.tile(y_kernel, [1, 1, 3, 1]), [1, 1, 1, 1], "SAME")
    mag_by_c = tf.sqrt(tf.square(x_grad) + tf.square(y_grad))
    ang_by_c = tf.atan2(y_grad, x_grad)
    mag = tf.reduce_max(mag_by_c, axis=-1)
    ang = tf.reduce_sum(ang_by_c * tf.one_hot(tf.argmax(mag_by_c, axis=-1), 3), axis=-1)
    p = pixels_in_cell
    patches = lambda t: tf.image.extract_patches(t[..., None], [1, p, p, 1], [1, p, p, 1], [1, 1, 1, 1], "VALID")
    mag, ang = patches(mag), patches(ang)
    idx = tf.math.floormod(ang, np.pi) / (np.pi / n_angle_bins)
    lo = tf.floor(idx)
    hi = lo + 1
    lo_w, hi_w = (hi - idx) * mag, (idx - lo) * mag
    hi = tf.math.floormod(hi, n_angle_bins)
    cells = tf.reduce_sum(tf.one_hot(tf.cast(lo, tf.int32), n_angle_bins) * lo_w[..., None]
                          + tf.one_hot(tf.cast(hi, tf.int32), n_angle_bins) * hi_w[..., None], -2)
    b = cells_in_block
    blocks = tf.image.extract_patches(cells, [1, b, b, 1], [1, 1, 1, 1], [1, 1, 1, 1], "VALID")
    return tf.reshape(tf.nn.l2_normalize(blocks, -1), [blocks.shape[0], -1])


def best_times(functions, repeat):
    """Best wall and CPU (all threads) seconds of each function. Rounds interleave them, so that
    a machine busy for a while slows every one alike rather than whichever ran then; CPU time
    is the steadier measure on a shared machine."""
    for fn in functions.values():
        fn()  # warm-up: tracing, XLA compilation, caches
    times = {name: [] for name in functions}
    for _ in range(repeat):
        for name, fn in functions.items():
            wall, cpu = time.perf_counter(), time.process_time()
            fn()
            times[name].append((time.perf_counter() - wall, time.process_time() - cpu))
    return {name: (min(w for w, _ in t), min(c for _, c in t)) for name, t in times.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import cv2
    import tensorflow as tf
    from skimage.feature import hog as skimage_hog

    images, source = load_images(args.images)
    n = len(images)
    HOG = load_kit_hog()
    batch = tf.constant(images)
    bgr = [np.ascontiguousarray(img[..., ::-1]) for img in images]
    opencv = cv2.HOGDescriptor((64, 128), (8, 8), (8, 8), (8, 8), 9)

    def kit_plain():
        HOG.USE_XLA = False
        try:
            return np.asarray(HOG.hog_descriptor(batch))
        finally:
            HOG.USE_XLA = True

    start = time.perf_counter()
    np.asarray(HOG.hog_descriptor(batch))
    kit_first = time.perf_counter() - start
    functions = {
        "kit HOG.py (XLA)": lambda: np.asarray(HOG.hog_descriptor(batch)),
        "kit HOG.py, plain TensorFlow (fallback without XLA)": kit_plain,
        "original starter HOG, re-created (TF, eager)": lambda: np.asarray(original_hog(batch)),
        "skimage.feature.hog": lambda: [skimage_hog(
            img, orientations=9, pixels_per_cell=(8, 8), cells_per_block=(1, 1), block_norm="L2",
            channel_axis=-1) for img in images],
        f"OpenCV {cv2.__version__} HOGDescriptor": lambda: [opencv.compute(img) for img in bgr],
    }
    times = best_times(functions, args.repeat)
    rows = list(times.items())

    # Sanity: with hard binning the kit equals skimage.
    ours = np.asarray(HOG.hog_descriptor(images[:100], hard_binning=True))
    ref = np.stack([skimage_hog(img, orientations=9, pixels_per_cell=(8, 8), cells_per_block=(1, 1),
                                block_norm="L2", channel_axis=-1) for img in images[:100]])

    original = times["original starter HOG, re-created (TF, eager)"][0]
    skimage_s = times["skimage.feature.hog"][0]
    opencv_s = times[rows[-1][0]][0]
    print(f"HOG of {n} RGB 128x64 images ({source}); 8x8 cells, 1x1 blocks, 9 bins; best of "
          f"{args.repeat} interleaved rounds after a warm-up; {os.cpu_count()} CPU cores "
          f"({platform.machine()}), TensorFlow {tf.__version__}.\n")
    print("| implementation | seconds | CPU seconds | speed-up vs original (re-created) | vs skimage "
          "| time / OpenCV's |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, (seconds, cpu) in rows:
        print(f"| {name} | {seconds:.3f} | {cpu:.3f} | {original / seconds:.1f}x | "
              f"{skimage_s / seconds:.1f}x | {seconds / opencv_s:.2f} |")
    kit = times["kit HOG.py (XLA)"][0]
    print(f"\nKit first call (tracing + XLA compilation included): {kit_first:.2f} s. "
          f"Original as measured on TF 1.x: {ORIGINAL_MEASURED_S} s, i.e. the kit is "
          f"{ORIGINAL_MEASURED_S / kit:.0f}x faster than that.")
    print(f"Kit with hard_binning=True vs skimage on 100 images: max |difference| = "
          f"{np.abs(ours - ref).max():.1e}")


if __name__ == "__main__":
    main()
