"""Measured spread behind Problem 2's grading thresholds (tests/problem_2/bars_p2.py).

    python dev/sweep/sweep_p2.py [--seeds 5]

For each threshold, the same measurement the test makes, over correct variants (the ways real solutions differ)
and seeds, and over the realistic mistakes the bar must still catch; prints markdown tables
(docs/thresholds.md, Problem 2). Uses the tests' stand-in networks (2048-vectors, 8 x 8 regions).
- 2.ii: training accuracy of the linear classifier after N steps of the given training code
  (SGD 0.01, batches of 100) on the tests' separable bottleneck set: softmax layer / softmax in
  the Dense / logits with from_logits=True, several initialisations.
- 2.vii: the brute-force planted-pattern margins for paddings from 1 pixel to a whole window.
- 2.x: |mean of the regions' scores - the pooled image's scores| for every model layout.
- 2.xii: relative difference of M and the finite differences, for correct M (image size, 299)
  and for the mutants (softmax probability, mean over channels, no abs, all scores).
"""
import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")
os.environ.setdefault("MPLBACKEND", "Agg")
REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests"), str(REPO / "Problem_2")]

import keras  # noqa: E402
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402

from problem_2 import bars_p2  # noqa: E402  (the tests' bars)
from problem_2.p2_support import (BOTTLENECK, IMG_SIZE, RED, GREEN, colour_base,  # noqa: E402
                                  colour_head, far_score, labelled_batch, planted_image,
                                  pooled_scores, random_head, region_offsets, saliency_rel_error,
                                  separable_bottlenecks, smooth_image, softmax, tiny_base,
                                  write_image)
from problem_2.probes_p2_grading import LAYOUTS, full_model  # noqa: E402  (the tests' models)
import retrain  # noqa: E402  (the reference: its given fit_classifier)
from utils import decode_jpeg, normalize_image, normalize_resize_image  # noqa: E402


def table(title, header, rows):
    print(f"\n### {title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        print("| " + " | ".join(str(c) for c in row) + " |")


# ---- 2.ii ------------------------------------------------------------------------------------

def classifier_variant(kind, seed):
    keras.utils.set_random_seed(seed)
    inputs = keras.Input((BOTTLENECK,))
    if kind == "softmax layer":
        out = keras.layers.Softmax()(keras.layers.Dense(3, name="classifier")(inputs))
        loss = keras.losses.CategoricalCrossentropy()
    elif kind == "softmax in Dense":
        out = keras.layers.Dense(3, activation="softmax", name="classifier")(inputs)
        loss = "categorical_crossentropy"
    else:
        out = keras.layers.Dense(3, name="classifier")(inputs)
        loss = keras.losses.CategoricalCrossentropy(from_logits=True)
    return keras.Model(inputs, out), loss


def sweep_training(seeds, steps_list=(25, 50, 100)):
    x, y = separable_bottlenecks()
    rows = []
    retrain.LOG_DIR = tempfile.mkdtemp(prefix="sweep-p2-logs-")
    for kind in ("softmax layer", "softmax in Dense", "logits, from_logits=True"):
        for steps in steps_list:
            accs = []
            for seed in range(seeds):
                model, loss = classifier_variant(kind, seed)
                batches = tf.data.Dataset.from_tensor_slices((x, y)).shuffle(10000, seed=seed) \
                    .batch(retrain.BATCH_SIZE).repeat()
                saved = sys.stdout
                sys.stdout = open(os.devnull, "w")  # summary() and fit's log
                try:
                    retrain.fit_classifier(model, loss, "accuracy", batches, steps)
                finally:
                    sys.stdout.close()
                    sys.stdout = saved
                out = np.asarray(model(x))
                accs.append(float(np.mean(out.argmax(1) == y.argmax(1))))
            rows.append([kind, steps, f"{min(accs):.0%}", f"{np.mean(accs):.0%}"])
    table(f"2.ii training accuracy ({seeds} initialisations; bar {bars_p2.TRAIN_ACCURACY_BAR:.0%} "
          f"after {bars_p2.TRAIN_STEPS} steps)", ["variant", "steps", "min", "mean"], rows)


def sweep_loss_metric():
    """The loss/metric check of 2.ii on the test's batch, for correct and wrong pairs."""
    scores, classes, _ = labelled_batch(np.random.default_rng(5))
    y = np.eye(3, dtype=np.float32)[classes]
    p = softmax(scores)
    ce = float(np.mean(-np.log(p[np.arange(len(y)), classes])))
    cce, bce = keras.losses.CategoricalCrossentropy, keras.losses.BinaryCrossentropy
    cases = [("probabilities, CategoricalCrossentropy()", p, cce(), "categorical_accuracy"),
             ("probabilities, 'categorical_crossentropy'", p, "categorical_crossentropy", "accuracy"),
             ("logits, CategoricalCrossentropy(from_logits=True)", scores, cce(from_logits=True),
              "accuracy"),
             ("MISTAKE probabilities, from_logits=True", p, cce(from_logits=True), "accuracy"),
             ("MISTAKE logits, CategoricalCrossentropy()", scores, cce(), "accuracy"),
             ("MISTAKE probabilities, BinaryCrossentropy / BinaryAccuracy", p, bce(),
              "binary_accuracy")]
    rows = []
    for name, out, loss, metric in cases:
        fn = keras.losses.get(loss) if isinstance(loss, str) else loss
        value = float(np.mean(np.asarray(fn(tf.constant(y), tf.constant(out, tf.float32)))))
        m = keras.metrics.get(metric if metric != "accuracy" else "categorical_accuracy")
        acc = float(np.mean(np.asarray(m(tf.constant(y), tf.constant(out, tf.float32)))))
        rows.append([name, f"{value:.4f}", f"{abs(value - ce) / ce:.1%}", f"{acc:.3f}"])
    table(f"2.ii loss and metric on the test's batch (cross-entropy {ce:.4f}, accuracy 0.5; "
          f"bars {bars_p2.LOSS_REL_TOL:g} relative, {bars_p2.METRIC_TOL:g})",
          ["output, loss", "loss", "off by", "metric"], rows)


# ---- 2.vii -----------------------------------------------------------------------------------

def brute_force(model, image_path, nH, nW, pad):
    """Windows padded by pad (pixels if >= 1, else a fraction of a window), one batch."""
    raw = decode_jpeg(image_path).numpy()
    H, W = raw.shape[:2]
    h, w = H / nH, W / nW
    windows = []
    for i in range(nH):
        for j in range(nW):
            ph, pw = (pad, pad) if pad >= 1 else (pad * h, pad * w)
            y0, y1 = int(max(0, i * h - ph)), int(min(H, (i + 1) * h + ph))
            x0, x1 = int(max(0, j * w - pw)), int(min(W, (j + 1) * w + pw))
            windows.append(normalize_resize_image(raw[y0:y1, x0:x1], IMG_SIZE))
    return model.predict(tf.stack(windows), verbose=0).reshape(nH, nW, -1)


def sweep_brute(tmp):
    grid, cells = (6, 8), {(2, 5): RED, (3, 2): GREEN}
    path = write_image(Path(tmp) / "planted.jpg", planted_image(240, 320, cells, grid),
                       quality=100)
    model = full_model(colour_base(), *colour_head())
    rows = []
    for pad, name in [(1, "1 pixel"), (0.1, "0.1 window"), (0.25, "0.25 window"),
                      (0.5, "0.5 window"), (1.0, "1 window")]:
        out = brute_force(model, str(path), *grid, pad)
        ties, gaps = [], []
        for (i, j), k in [((2, 5), 0), ((3, 2), 1)]:
            s = out[:, :, k]
            ties.append(s.max() - s[i, j])
            gaps.append(s[i, j] - far_score(s, (i, j)))
        rows.append([name, f"{max(ties):.3f}", f"{min(gaps):.3f}"])
    table(f"2.vii planted patterns (bars: top - holding window <= {bars_p2.BRUTE_TIE}, holding - best "
          f"far window >= {bars_p2.BRUTE_FAR_GAP})",
          ["padding", "top score - holding window (max)", "holding - best far window (min)"], rows)


# ---- 2.x -------------------------------------------------------------------------------------

def sweep_conv(tmp, seeds):
    import detect

    path = write_image(Path(tmp) / "img.jpg", smooth_image(200, 260, seed=6))
    rows = []
    for layout in LAYOUTS:
        worst, scale = 0.0, 0.0
        for seed in range(seeds):
            base = tiny_base(seed=seed)
            kernel, bias = random_head(seed=seed, scale=2.0)
            model = full_model(base, kernel, bias, layout)
            detect.get_conv_model.cache_clear()
            out = np.asarray(detect.compute_convolutional_KxK_classification(model, str(path)))
            logits = pooled_scores(base, path, kernel, bias)
            _, d = region_offsets(out, logits)
            worst = max(worst, float(np.abs(d).max() / max(1.0, np.abs(logits).max())))
            scale = max(scale, float(np.abs(logits).max()))
        rows.append([layout, f"{worst:.1e}", f"{scale:.2f}"])
    table(f"2.x regions vs pooled image ({seeds} seeds; bar {bars_p2.CONV_TOL:.0e})",
          ["layout", "max relative difference", "max |logit|"], rows)


# ---- 2.xii -----------------------------------------------------------------------------------

def saliency_map(mode, model, base, kernel, bias, path):
    raw = tf.cast(decode_jpeg(path), tf.float32)
    with tf.GradientTape() as tape:
        tape.watch(raw)
        x = normalize_resize_image(raw, IMG_SIZE)[tf.newaxis]
        if mode == "299":
            tape.watch(x)
        scores = tf.matmul(base(x), kernel) + bias
        top = int(tf.argmax(scores[0]))
        target = {"softmax probability": model(x)[0, top],
                  "all scores": tf.reduce_sum(scores)}.get(mode, scores[0, top])
    w = tape.gradient(target, x if mode == "299" else raw)
    w = w[0] if mode == "299" else w
    if mode == "mean over channels":
        return tf.reduce_mean(tf.abs(w), -1).numpy(), top
    if mode == "no abs":
        return tf.reduce_max(w, -1).numpy(), top
    return tf.reduce_max(tf.abs(w), -1).numpy(), top


def sweep_saliency(tmp, seeds):
    path = Path(tmp) / "img.jpg"
    write_image(path, smooth_image(48, 64, seed=9), quality=100)
    raw = np.asarray(tf.io.decode_jpeg(tf.io.read_file(str(path)), channels=3))
    modes = ["image size (reference)", "299", "softmax probability", "mean over channels",
             "no abs", "all scores"]
    rows = []
    for mode in modes:
        errs = []
        for seed in range(seeds):
            base = tiny_base(seed=seed + 2)
            kernel, bias = random_head(seed=seed + 2, scale=2.0)
            model = full_model(base, kernel, bias)
            M, top = saliency_map(mode, model, base, kernel.astype(np.float32), bias, str(path))
            errs.append(saliency_rel_error(M, top, base, kernel, bias, path, raw)[0])
        rows.append([mode, f"{min(errs):.2%}", f"{max(errs):.2%}"])
    table(f"2.xii relative difference of M and finite differences ({seeds} seeds; bar "
          f"{bars_p2.SALIENCY_TOL:.0%})", ["M computed as", "min", "max"], rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--only", choices=["ii", "vii", "x", "xii"], action="append",
                        help="sweep only these parts (default: all)")
    args = parser.parse_args()
    only = set(args.only or ["ii", "vii", "x", "xii"])
    tf.get_logger().setLevel("ERROR")  # retracing warnings of the many small models
    with tempfile.TemporaryDirectory() as tmp:
        if "ii" in only:
            sweep_loss_metric()
            sweep_training(args.seeds)
        if "vii" in only:
            sweep_brute(tmp)
        if "x" in only:
            sweep_conv(tmp, args.seeds)
        if "xii" in only:
            sweep_saliency(tmp, args.seeds)


if __name__ == "__main__":
    main()
