"""Benchmark of Problem 2's pipelines on Inception-v3 (random weights: nothing to download).

    python dev/bench/bench_p2.py [--images 96] [--repeat 3] [--only cache|pipeline]

Side by side, in one run, on the same model:
1. bottleneck extraction: the raw model on in-memory batches of 32 vs the kit's real
   pipeline, get_bottleneck_dataset() reading JPEG files (decode, resize, normalise);
2. detection of one image: the original's brute force, one model.predict per window (8 x 8),
   vs the kit's conv scheme (one pass to mixed10) and the kit's batched brute force;
3. the bottleneck cache: retrain()'s bottleneck step on a first run (empty cache: extract and
   store) vs a second run (same images and weights: read the cache), in-process; and the
   whole `python retrain.py --weights none --steps 300` command, first vs second run.
Times are the best of --repeat runs after a warm-up (tf.function tracing excluded); the
baseline and the kit alternate, so that other work on the machine slows both alike.
Uses the course images of ../shared/datasets/P2_cats_and_dogs when present, else
generated 500 x 375 JPEGs. Prints a markdown table with the ratios and the bars.
"""
import argparse
import contextlib
import io
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("MPLBACKEND", "Agg")
REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "Problem_2"))

import keras  # noqa: E402
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402

import detect  # noqa: E402
import retrain  # noqa: E402
from utils import IMG_SIZE, LABELS, decode_jpeg, normalize_resize_image  # noqa: E402

DATA = Path(os.environ.get("KIT_DATASETS", REPO.parent / "shared" / "datasets")) / "P2_cats_and_dogs"


def best_time(fn, repeat):
    fn()  # warm-up: tf.function tracing, file caches
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def image_folder(root, n_images):
    """root/{cat,dog,neg}/ with n_images in all: links to the course images, or generated."""
    per_class = n_images // 3
    real = (DATA / "train").is_dir()
    rng = np.random.default_rng(0)
    for label in LABELS:
        (root / label).mkdir(parents=True)
        if real:
            for f in sorted((DATA / "train" / label).glob("*.jpg"))[:per_class]:
                os.symlink(f, root / label / f.name)
        else:
            from PIL import Image
            for k in range(per_class):
                img = rng.integers(0, 256, (375, 500, 3), dtype=np.uint8)
                Image.fromarray(img).save(root / label / f"{k:03d}.jpg", quality=90)
    return real


def detection_image(tmp):
    images = sorted((DATA / "catswithdogs").glob("*.jpg"))
    if images:
        return str(images[0])
    from PIL import Image
    path = Path(tmp) / "detect.jpg"
    Image.fromarray(np.random.default_rng(1).integers(0, 256, (375, 500, 3), np.uint8)).save(path)
    return str(path)


def brute_force_one_call_per_window(model, image_path, nH=8, nW=8):
    """The original starter's way: crop, resize and model.predict each window on its own."""
    image = decode_jpeg(image_path).numpy()
    height, width, _ = image.shape
    win_h, win_w = height / nH, width / nW
    result = np.zeros((nH, nW, 3))
    for row in range(nH):
        for col in range(nW):
            top, bottom = int(max(0, (row - 0.25) * win_h)), int(min(height, (row + 1.25) * win_h))
            left, right = int(max(0, (col - 0.25) * win_w)), int(min(width, (col + 1.25) * win_w))
            window = normalize_resize_image(image[top:bottom, left:right], IMG_SIZE)
            result[row, col] = model.predict(window[np.newaxis], verbose=0)[0]
    return result


def quiet(fn, *args, **kwargs):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return fn(*args, **kwargs)


def bench_cache(base, folder, n, repeat):
    """First vs second run of retrain()'s bottleneck step, alternating; best of repeat."""
    cache_dir = Path(tempfile.mkdtemp(prefix="bench-bottlenecks-"))
    first, second = [], []
    try:
        for _ in range(repeat):
            shutil.rmtree(cache_dir, ignore_errors=True)
            for times in (first, second):
                start = time.perf_counter()
                quiet(retrain.cached_bottleneck_dataset, base, str(folder), IMG_SIZE,
                      cache_dir=str(cache_dir))
                times.append(time.perf_counter() - start)
        start = time.perf_counter()
        key = retrain.bottleneck_cache_key(base, IMG_SIZE)
        t_key = time.perf_counter() - start
    finally:
        shutil.rmtree(cache_dir, ignore_errors=True)
    print(f"| bottleneck step of retrain(), {n} images | first run (extract, store): "
          f"{min(first):.1f} s | second run (read the cache): {min(second):.2f} s "
          f"(of which the weights fingerprint {t_key:.2f} s, key {key}) | "
          f"{min(first) / min(second):.0f}x | second run <= 5 s |")


def bench_command(folder, n, repeat, steps=300):
    """`python retrain.py --weights none --steps 300` on a copy of Problem_2: first run (empty
    cache) vs second run, alternating; best of repeat."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-retrain-"))
    problem = tmp / "Problem_2"
    problem.mkdir()
    for f in (REPO / "Problem_2").glob("*.py"):
        shutil.copy2(f, problem / f.name)
    cmd = [sys.executable, str(problem / "retrain.py"), "--image_dir", str(folder),
           "--weights", "none", "--steps", str(steps)]
    first, second = [], []
    try:
        for _ in range(repeat):
            shutil.rmtree(problem / "bottlenecks", ignore_errors=True)
            for times in (first, second):
                start = time.perf_counter()
                result = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
                times.append(time.perf_counter() - start)
                if result.returncode != 0:
                    sys.exit(f"retrain.py failed:\n{result.stderr[-2000:]}")
            if "cached in" not in result.stdout:
                sys.exit("the second retrain.py run did not use the bottleneck cache")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"| `retrain.py --weights none --steps {steps}`, {n} images | first run: "
          f"{min(first):.1f} s | second run: {min(second):.1f} s | "
          f"{min(first) / min(second):.1f}x | faster by the extraction time |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--images", type=int, default=96,
                        help="images for bottleneck extraction (a multiple of 3 * 32)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--command_repeat", type=int, default=1,
                        help="first/second pairs of the whole retrain.py command (slow)")
    parser.add_argument("--only", choices=["cache", "pipeline"],
                        help="only the bottleneck cache, or only extraction and detection")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]  # other work on the machine skews every timing

    base = keras.applications.InceptionV3(input_shape=(IMG_SIZE, IMG_SIZE, 3), include_top=False,
                                          pooling="avg", weights=None)
    classifier = keras.layers.Dense(3, name="classifier")
    model = keras.Sequential([base, classifier, keras.layers.Softmax()])
    model(np.zeros((1, IMG_SIZE, IMG_SIZE, 3), np.float32))
    batch = retrain.BOTTLENECK_BATCH_SIZE

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "train"
        real = image_folder(folder, args.images)
        n = 3 * (args.images // 3)
        if args.only == "cache":
            print_header(args, load_before, real)
            bench_cache(base, folder, n, args.repeat)
            bench_command(folder, n, args.command_repeat)
            return
        x = np.random.default_rng(0).uniform(-1, 1, (batch, IMG_SIZE, IMG_SIZE, 3)).astype(np.float32)

        def raw_model():
            for _ in range(n // batch):
                base.predict_on_batch(x)

        def kit_pipeline():
            with contextlib.redirect_stdout(io.StringIO()):
                retrain.get_bottleneck_dataset(base, str(folder), IMG_SIZE)

        t_raw, t_kit = [], []
        for _ in range(args.repeat):
            t_raw.append(best_time(raw_model, 1))
            t_kit.append(best_time(kit_pipeline, 1))
        raw_ips, kit_ips = n / min(t_raw), n / min(t_kit)

        image = detection_image(tmp)
        t_loop, t_brute, t_conv = [], [], []
        for _ in range(args.repeat):
            t_loop.append(best_time(lambda: brute_force_one_call_per_window(model, image), 1))
            t_brute.append(best_time(
                lambda: detect.compute_brute_force_classification(model, image), 1))
            t_conv.append(best_time(
                lambda: detect.compute_convolutional_KxK_classification(model, image), 1))
        t_loop, t_brute, t_conv = min(t_loop), min(t_brute), min(t_conv)

        source = "course JPEGs" if real else "generated JPEGs"
        print_header(args, load_before, real)
        print(f"| bottleneck extraction, {n} images | raw model, in-memory batches of {batch}: "
              f"{raw_ips:.1f} img/s | get_bottleneck_dataset on {source} (decode, resize, "
              f"normalise): {kit_ips:.1f} img/s | {kit_ips / raw_ips:.0%} | >= 90% |")
        print(f"| detection of one image, 8 x 8 | brute force, one model.predict per window: "
              f"{t_loop:.2f} s | conv scheme (one pass to mixed10): {t_conv:.3f} s | "
              f"{t_loop / t_conv:.0f}x | >= 40x |")
        print(f"| brute force, 8 x 8 windows | one model.predict per window: {t_loop:.2f} s | "
              f"batched (one predict call): {t_brute:.2f} s | {t_loop / t_brute:.1f}x | >= 2x |")
        if args.only is None:
            bench_cache(base, folder, n, args.repeat)
            bench_command(folder, n, args.command_repeat)


def print_header(args, load_before, real):
    print(f"Inception-v3 (weights=None), TensorFlow {tf.__version__}, Keras {keras.__version__}, "
          f"{os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}); "
          f"{'course' if real else 'generated'} JPEGs; best of {args.repeat} after a warm-up "
          f"(cache: best of {args.repeat} first/second pairs, command: "
          f"{args.command_repeat}); load average before: {load_before:.1f}, now: "
          f"{os.getloadavg()[0]:.1f}\n")
    print("| what | baseline | kit | ratio | bar |")
    print("| --- | --- | --- | --- | --- |")


if __name__ == "__main__":
    main()
