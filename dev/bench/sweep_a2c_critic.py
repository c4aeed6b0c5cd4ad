"""Problem 3: the spread of reasonable critics on the measurements behind the tests' bars.

    python dev/bench/sweep_a2c_critic.py [--no-short-runs]

Each critic (the reference, and the variants students write: MSE with
shape (batch,), sum / half / mean of td^2, other hidden sizes and depths, a functional
model with Keras' default initialisers, other learning rates) is measured exactly as
tests/problem_3/test_a2c.py measures it (its functions are imported from there), next to the
bars of tests/problem_3/bars_p3.py:
- loss drop: mean squared TD error, mean of the last 10 of 400 steps / the first
  (bar LOSS_DROP_BAR);
- constant reward: max |V(s) - r / (1 - GAMMA)| after 1000 steps, the worse of the two ends
  of the test's range of r (bar VALUE_TOLERANCE);
- short run (3.vi): mean test reward of the trained policy minus a random one's (bar
  SHORT_RUN_MARGIN, or SHORT_RUN_STANDARD_ERRORS standard errors), over seeds 1, 2, 3 until one
  passes, as the test.
Prints a markdown table; docs/thresholds.md (Problem 3) keeps it.
"""
import argparse
import importlib.util
import os
import sys
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")  # TF 2.21 prints its oneDNN notice regardless of the log level
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def load_tests():
    spec = importlib.util.spec_from_file_location("p3_test_a2c", REPO / "tests" / "problem_3" / "test_a2c.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def critic_classes(a2c):
    import tensorflow as tf
    keras = tf.keras
    GAMMA = a2c.GAMMA

    def dense_stack(hidden, init=True):
        kw = dict(kernel_initializer=keras.initializers.RandomNormal(stddev=.1),
                  bias_initializer=keras.initializers.Constant(.1)) if init else {}
        return [keras.layers.Dense(h, activation="relu", **kw) for h in hidden] + [keras.layers.Dense(1)]

    class Variant(a2c.Critic):
        hidden, init, lr, loss_kind, functional = (128,), True, .01, "mean", False

        def __init__(self, state_dim):
            self.state_dim = state_dim
            layers = dense_stack(self.hidden, self.init)
            if self.functional:
                x = inputs = keras.Input(shape=(state_dim,))
                for layer in layers:
                    x = layer(x)
                self.nn = keras.Model(inputs, x)
            else:
                self.nn = keras.Sequential([keras.Input(shape=(state_dim,))] + layers)
            self.optimizer = keras.optimizers.Adam(self.lr)

        def td_error_and_loss(self, state, reward, state_next):
            value = self.nn(state)
            target = reward + GAMMA * tf.stop_gradient(self.nn(state_next))
            td_error = target - value
            if self.loss_kind == "mse":
                loss = keras.losses.MSE(target, value)  # shape (batch,): the tape sums it
            elif self.loss_kind == "sum":
                loss = tf.reduce_sum(td_error ** 2)
            elif self.loss_kind == "half":
                loss = .5 * tf.reduce_mean(td_error ** 2)
            else:
                loss = tf.reduce_mean(td_error ** 2)
            return td_error, loss

    def variant(**kw):
        return type("Critic_" + "_".join(f"{k}{v}" for k, v in kw.items()), (Variant,), kw)

    return {
        "reference (A2C.py)": a2c.Critic,
        "keras.losses.MSE, shape (batch,)": variant(loss_kind="mse"),
        "reduce_sum(td^2)": variant(loss_kind="sum"),
        "0.5 * reduce_mean(td^2)": variant(loss_kind="half"),
        "32 hidden units": variant(hidden=(32,)),
        "64 hidden units": variant(hidden=(64,)),
        "256 hidden units": variant(hidden=(256,)),
        "two hidden layers (64, 64)": variant(hidden=(64, 64)),
        "functional, Keras default init": variant(functional=True, init=False),
        "Adam(1e-3)": variant(lr=1e-3),
        "Adam(3e-3)": variant(lr=3e-3),
        "Adam(3e-2)": variant(lr=3e-2),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-short-runs", action="store_true", help="skip the 3.vi short runs")
    parser.add_argument("--only", nargs="+", help="only these critics (names as in the table)")
    args = parser.parse_args(argv)
    t = load_tests()
    from problem_3 import bars_p3
    a2c = t.kit.load(3, "A2C")  # this checkout's Problem_3/A2C.py: the reference
    import keras
    rows, starts = [], []
    for name, cls in critic_classes(a2c).items():
        if args.only and name not in args.only:
            continue

        def make(cls=cls):
            keras.utils.set_random_seed(0)
            return cls(t.STATE_DIM)
        first, last = t.measure_loss_drop(make())
        starts.append(float(np.max(make().nn(t.constant_reward_batch()[0]))))
        value_err = max(float(np.abs(t.measure_constant_reward(make(), r) - r / (1 - a2c.GAMMA)).max())
                        for r in t.CONSTANT_REWARDS)
        short = margin = float("nan")
        seed = None
        if not args.no_short_runs:
            import contextlib
            import io
            for seed in (1, 2, 3):  # as the test: the first seed whose run beats the margin
                with contextlib.redirect_stdout(io.StringIO()):
                    trained, baseline, margin = t.short_run(a2c, seed, lambda cls=cls: cls(t.STATE_DIM))
                short = float(np.mean(trained) - np.mean(baseline))
                if short > margin:
                    break
        rows.append((name, last / first, value_err, short, margin, seed))
        print(f"{name}: {rows[-1][1:]}", file=sys.stderr, flush=True)

    print("| critic | loss drop (last / first) | max abs(V - r / (1 - GAMMA)) | short run: trained - random "
          "(margin), seed |")
    print("|---|---:|---:|---:|")
    for name, drop, err, short, margin, seed in rows:
        print(f"| {name} | {drop:.3f} | {err:.3f} | {short:.1f} ({margin:.1f}), seed {seed} |")
    drops, errs, shorts = zip(*[(r[1], r[2], r[3] - r[4]) for r in rows])
    print(f"\nWorst over the sweep: loss drop {max(drops):.3f} (bar < {bars_p3.LOSS_DROP_BAR}), "
          f"max abs(V - r / (1 - GAMMA)) {max(errs):.3f} (bar < {bars_p3.VALUE_TOLERANCE}), short run "
          f"{min(shorts):+.1f} over its margin ({bars_p3.SHORT_RUN_MARGIN:g} or "
          f"{bars_p3.SHORT_RUN_STANDARD_ERRORS} standard errors).\nHighest V(s) of a new critic on the "
          f"constant-reward states: {max(starts):.3f} (the test draws r where every start lies more than "
          f"{4 * bars_p3.VALUE_TOLERANCE:g} from the target: possible for every start below "
          f"{max(t.CONSTANT_REWARDS) / (1 - a2c.GAMMA) - 4 * bars_p3.VALUE_TOLERANCE:g}).")


if __name__ == "__main__":
    main()
