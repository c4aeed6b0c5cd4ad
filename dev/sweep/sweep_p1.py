"""Sweep: how far apart do reasonable Problem 1 solutions land? (sets the tests' accuracy bars)

    python dev/sweep/sweep_p1.py [--seeds 0 1 2] [--hog] [--quick] [--only non_linear]

(The bars printed are the tests' own, from tests/problem_1/bars_p1.py; the data sets are drawn
by the tests' own helper, tests/problem_1/p1_support.py.)

Builds variants of the reference svm_tf.py with regions replaced (as a student might write
them: other sane lr / lam, a mean or a per-sample loss summed by the tape, 0.5 * lam, other
basis functions, numpy or tensor returns) and runs each on the graded tests' own settings (data
sizes, epochs, seeds). Prints, per setting, every variant's accuracy and the min / median, next
to the bar the test uses. --hog also runs `--type hog`'s training (600 epochs) on the real data
set for a few hyperparameters, next to scikit-learn's LinearSVC.
"""
import argparse
import importlib.util
import os
import statistics
import sys
import tempfile
import textwrap
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "Problem_1")]
from grader.regions import find_regions  # noqa: E402
from problem_1 import bars_p1  # noqa: E402  (the tests' bars)
from problem_1.p1_support import OFF_ORIGIN_SHIFT, moved, toy_data  # noqa: E402  (the tests' toy data sets)

REF = (ROOT / "Problem_1" / "svm_tf.py").read_text(encoding="utf-8")

LOSSES = {
    # Eq. (1) as a scalar: the reference.
    "mean": None,
    "mean, 0.5*lam": """
        hinge = tf.reduce_mean(tf.maximum(0.0, 1.0 - y * y_est))
        total_loss = hinge + 0.5 * lam * tf.reduce_sum(tf.square(W))""",
    # One value per sample (keras hinge), averaged by the reference's train_step.
    "vector, averaged": """
        total_loss = tf.keras.losses.hinge(y, y_est) + lam * tf.reduce_sum(tf.square(W))""",
}
# One value per sample and a train_step that does not average it: the tape sums (batch x lr).
SUMMED_STEPS = {
    "svm.train_step": """
        with tf.GradientTape() as tape:
            y_est = model(x, is_prediction=False)
            current_loss = loss(y_est, y, model.W, params["lam"])
        grads = tape.gradient(current_loss, model.trainable_variables)
        optimizer.apply_gradients(zip(grads, model.trainable_variables))
        y_pred = model(x, is_prediction=True)""",
}
LRS = (0.01, 0.05, 0.1, 0.5)
LAMS = (1e-4, 1e-3, 5e-3, 1e-2)

PHIS = {
    "circle": {
        "[x1, x2, x1*x2] (reference)": None,
        "[x1*x2]": "phi = np.asarray(x[:, :1] * x[:, 1:2], dtype=np.float32)",
        "[x1, x2, x1*x2] as a tf.Tensor": "x = tf.constant(x, tf.float32)\nphi = tf.concat([x, x[:, :1] * x[:, 1:2]], 1)",
        "[x1, x2, x1^2, x2^2, x1*x2]": "phi = np.c_[x, x ** 2, x[:, 0] * x[:, 1]].astype(np.float32)",
    },
    "inner_circle": {
        "[x1, x2, x1^2+x2^2] (reference)": None,
        "[x1^2+x2^2]": "phi = np.sum(np.square(x), axis=1, keepdims=True).astype(np.float32)",
        "[x1^2, x2^2]": "phi = np.square(x).astype(np.float32)",
        "[x1, x2, x1^2, x2^2] as a tf.Tensor": "x = tf.constant(x, tf.float32)\nphi = tf.concat([x, x ** 2], 1)",
        "[x1, x2, sqrt(x1^2+x2^2)]": "phi = np.c_[x, np.hypot(x[:, 0], x[:, 1])].astype(np.float32)",
    },
}


def splice(text, bodies):
    """text with the regions named in bodies ({where: code}) replaced by that code."""
    lines = text.splitlines()
    for r in sorted(find_regions(text), key=lambda r: -r.start):
        if r.where in bodies:
            code = textwrap.dedent(bodies[r.where]).strip("\n").splitlines()
            lines[r.start + 1:r.end] = [r.indent + ln if ln.strip() else "" for ln in code]
    return "\n".join(lines) + "\n"


_tmp = Path(tempfile.mkdtemp(prefix="sweep_p1_"))


def module(bodies, tag=[0]):
    """Import a variant of svm_tf.py (its siblings come from Problem_1)."""
    tag[0] += 1
    path = _tmp / f"svm_tf_v{tag[0]}.py"
    path.write_text(splice(REF, bodies))
    spec = importlib.util.spec_from_file_location(f"svm_tf_v{tag[0]}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def toy(generate, n_train, n_eval, n_pred, seed):
    return toy_data(generate, n_train, n_eval, n_pred, seed, "sweep")


def accuracy(mod, data, y_true, epochs, seed, phi=None):
    import keras
    keras.utils.set_random_seed(seed)
    kwargs = {"basis_function": phi} if phi is not None else {}
    y_pred = np.asarray(mod.svm(data, epochs=epochs, **kwargs)).reshape(-1, 1)
    return 100.0 * float(np.mean(y_pred == np.asarray(y_true).reshape(-1, 1)))


def summary(name, values, bar):
    acc = sorted(values.values())
    worst = min(values, key=values.get)
    print(f"  -> {name}: min {acc[0]:.1f}% ({worst}), median {statistics.median(acc):.1f}%, "
          f"max {acc[-1]:.1f}%; bar {bar}")


def quiet(fn, *args, **kwargs):
    import contextlib
    import io
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kwargs)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds (the tests use 0)")
    parser.add_argument("--hog", action="store_true", help="also the 600-epoch HOG runs (minutes)")
    parser.add_argument("--quick", action="store_true", help="lr/lam corners only")
    parser.add_argument("--only", default="", help="run only the settings whose title contains this")
    args = parser.parse_args()
    import utils
    from sklearn.svm import LinearSVC

    lrs, lams = ((0.01, 0.5), (1e-4, 1e-2)) if args.quick else (LRS, LAMS)
    variants = {}
    for loss_name, body in LOSSES.items():
        for lr in lrs:
            for lam in lams:
                bodies = {"svm": f'"lr": {lr},\n"lam": {lam},'}
                if body:
                    bodies["loss"] = body
                variants[f"{loss_name}, lr {lr}, lam {lam}"] = bodies
    # Summed by the tape: the step is batch size (32) times larger; sane lr are 32x smaller.
    for lr in (0.0005, 0.001, 0.005, 0.01):
        for lam in lams:
            variants[f"vector, summed, lr {lr}, lam {lam}"] = {
                "svm": f'"lr": {lr},\n"lam": {lam},', "loss": LOSSES["vector, averaged"], **SUMMED_STEPS}

    # name: (generator, n_train, n_eval, n_pred, epochs, bar as the tests state it)
    b = bars_p1
    settings = {
        "linear (1.ii grading: 5000/1000/1000, 10 epochs)":
            ("generate_data_lin", 5000, 1000, 1000, 10, f">= {b.LINEAR_BAR}%"),
        "non_linear (1.ii grading: 5000/1000/1000, 20 epochs)":
            ("generate_data_non_lin", 5000, 1000, 1000, 20, f">= {b.NON_LINEAR_BAR}%"),
        "non_linear (1.ii metrics test: 2000/500, 5 epochs; eval accuracy)":
            ("generate_data_non_lin", 2000, 500, 500, 5, f"> {b.METRICS_TRAIN_FLOOR:g}% train"),
        "linear (1.ii self-check: 3000/500/1000, 10 epochs)":
            ("generate_data_lin", 3000, 500, 1000, 10, f">= {b.LINEAR_BAR}%"),
    }
    # The grading's linear set moved along (1, 1) by the farthest shift it draws, either way.
    far = max(OFF_ORIGIN_SHIFT)
    for shift in (far, -far):
        settings[f"linear moved by {shift:+g} (1, 1) (1.ii grading: 5000/1000/1000, 10 epochs)"] = (
            "generate_data_lin", 5000, 1000, 1000, 10, f">= {b.LINEAR_BAR}%", shift)
    for title, (gen, n_tr, n_ev, n_pr, epochs, bar, *shift) in settings.items():
        if args.only not in title:
            continue
        for seed in args.seeds:
            data, y_true = toy(getattr(utils, gen), n_tr, n_ev, n_pr, seed)
            if shift:
                data = moved(data, shift[0])
            svc = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(
                data["x_train"], data["y_train"].ravel())
            svc_acc = 100.0 * np.mean(svc.predict(data["x_pred"]) == y_true.ravel())
            print(f"\n{title}, seed {seed}: LinearSVC {svc_acc:.1f}%")
            values = {}
            for name, bodies in variants.items():
                values[name] = quiet(accuracy, module(bodies), data, y_true, epochs, seed)
                print(f"  {name:<40} {values[name]:6.1f}%", flush=True)
            summary(title, values, bar)

    if args.only and args.only not in "basis":
        return hog(variants, lrs, lams) if args.hog else None
    print("\nBasis functions (1.vi grading: 5000/1000/1000, 10 epochs, the reference svm())")
    ref = module({})
    for kind, phis in PHIS.items():
        for seed in args.seeds:
            data, y_true = toy(lambda n: utils.generate_data_basis(kind, n), 5000, 1000, 1000, seed)
            values, svcs = {}, {}
            for name, body in phis.items():
                where = "circle_phi" if kind == "circle" else "inner_circle_phi"
                mod = module({where: body}) if body else ref
                phi = getattr(mod, where)
                values[name] = quiet(accuracy, ref, data, y_true, 10, seed, phi)
                f = lambda x: np.asarray(phi(x), dtype=np.float64)  # noqa: E731
                svc = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(
                    f(data["x_train"]), data["y_train"].ravel())
                svcs[name] = 100.0 * np.mean(svc.predict(f(data["x_pred"])) == y_true.ravel())
                print(f"  {kind}, seed {seed}: {name:<38} SVM {values[name]:6.1f}%  LinearSVC {svcs[name]:6.1f}%")
            summary(f"{kind} SVM", values, f">= {bars_p1.BASIS_BAR}%")
            summary(f"{kind} LinearSVC", svcs, f">= {bars_p1.BASIS_BAR}%")

    if args.hog:
        hog(variants, lrs, lams)


def hog(variants, lrs, lams):
    from sklearn.svm import LinearSVC
    datasets = os.environ.get("KIT_DATASETS") or ROOT.parent / "shared" / "datasets"
    npz = Path(datasets) / "P1_pedestrians" / "pedestrian_dataset.npz"
    ref = module({})
    (x_train, y_train), (x_eval, y_eval), (x_pred, y_true) = ref.get_hog_data(str(npz))
    svc = LinearSVC(loss="hinge", C=1.0, max_iter=50000, random_state=0).fit(x_train, y_train.ravel())
    svc_acc = 100.0 * np.mean(svc.predict(x_pred) == y_true.ravel())
    print(f"\nhog (1.ix end to end: 600 epochs, real-photo data set): LinearSVC {svc_acc:.2f}%")
    data = {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
            "x_pred": x_pred, "name": "sweep"}
    values = {}
    for name, bodies in variants.items():
        if name.startswith("mean, lr") or name.startswith("vector, summed, lr 0.001"):
            values[name] = quiet(accuracy, module(bodies), data, y_true, 600, 1)
            print(f"  {name:<40} {values[name]:6.2f}%", flush=True)
    summary("hog", values, f"e2e: LinearSVC - {bars_p1.HOG_MARGIN:g} points")


if __name__ == "__main__":
    main()
