"""Benchmark of Problem 3: the reference actor-critic on CartPole-v0, five seeds.

    python dev/bench/bench_a2c.py [--seeds 2 3 4 5 6] [--episodes 90] [--long 0] [--a2c PATH]
    python dev/bench/bench_a2c.py --side-by-side [--seeds 1 2 ... 10] [--a2c PATH]

--side-by-side: the original TF1 A2C.py (dev/bench/bench_a2c_original.py, needs
tf-keras: pip install --no-deps -r dev/bench/requirements-bench.txt) and the kit's A2C.py
on the same seeds (default 1-10), each run in its own process, one after the other, the two
interleaved seed by seed. Per seed and program: the first training episode at 200, the
number of episodes at 200, the mean of the last 10 episodes, the three test rewards; then
both distributions' medians with a two-sided Mann-Whitney U test (scipy), and the median
ratio of the training times (kit / original; absolute seconds depend on the machine's load).
--lockstep: the original's and the kit's Actor and Critic from the same initial weights, 20
critic-then-actor updates on one fixed batch; prints how far the kit's weights end from the
original's, with the kit's Adam epsilon (1e-8, the original's) and with Keras' default 1e-7.

Per seed: the mean reward of the last 10 of 90 training episodes, the rewards of the
NUM_TEST_EPISODES test episodes (as `python A2C.py` runs them, unrendered) and the
training wall time. Bars (handout: "above 100 somewhat consistently"): last-10 mean >= 100
on at least 4 of 5 seeds, every test episode reaches 200 on at least 3 of 5, <= 120 s per
training run. In the same run, the replay buffer against the original's (one np.vstack per
step, a trim to the last MAX_REPLAY_BUFFER_SIZE rows at each episode start), replaying the
first seed's episode lengths with its add/sample pattern. --long N also trains the first
seed for N episodes and reports the first episode at which the 100-episode moving average
reaches 195 (CartPole's "solved").
Prints markdown tables.
"""
import argparse
import contextlib
import importlib.util
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
PROBLEM = REPO / "Problem_3"
ORIGINAL = Path(__file__).resolve().parent / "bench_a2c_original.py"


def load_a2c(path=PROBLEM / "A2C.py"):
    if str(Path(path).parent) not in sys.path:  # its `import a2c_utils` (a given file beside it)
        sys.path.insert(0, str(Path(path).parent))
    spec = importlib.util.spec_from_file_location("a2c_bench", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # autograph looks the module up to convert its methods
    spec.loader.exec_module(module)
    return module


class VStackBuffer:
    """The original's replay buffer: one (n, 2*state_dim + 2) array grown with np.vstack per
    step. The original trimmed it to the last max_size rows at each episode start; here the
    trim happens once it holds a full episode more than that (about the same cost)."""

    def __init__(self, max_size, state_dim, max_ep_steps):
        self.data = np.zeros((0, 2 * state_dim + 2))
        self.max_size, self.state_dim, self.slack = max_size, state_dim, max_ep_steps

    def __len__(self):
        return self.data.shape[0]

    def add(self, state, action, reward, state_next):
        if self.data.shape[0] >= self.max_size + self.slack:
            self.data = self.data[-self.max_size:, :]
        self.data = np.vstack((self.data, np.hstack((state, action, reward, state_next))))

    def sample(self, batch_size):
        d = self.state_dim
        rows = self.data[np.random.choice(self.data.shape[0], batch_size, replace=False)]
        return (rows[:, 0:d], rows[:, d:d + 1].astype(np.int32), rows[:, d + 1:d + 2],
                rows[:, d + 2:2 * d + 2])


class CountingEnv:
    """Records the length of every episode of the wrapped environment."""

    def __init__(self, env):
        self.env, self.lengths = env, []
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def reset(self, **kwargs):
        self.lengths.append(0)
        return self.env.reset(**kwargs)

    def step(self, action):
        self.lengths[-1] += 1
        return self.env.step(action)


def train_seed(a2c, seed, episodes):
    import keras
    env = CountingEnv(a2c.make_env())
    keras.utils.set_random_seed(seed)
    actor = a2c.Actor(4, 2)
    critic = a2c.Critic(4)
    start = time.perf_counter()
    history = a2c.train(env, actor, critic, episodes, seed=seed)
    seconds = time.perf_counter() - start
    return history, seconds, actor, env.lengths


def buffer_pattern_seconds(make_buffer, lengths, batch_size, rng_seed=0):
    """Time the buffer operations of a training run (add every step, sample once full)."""
    np.random.seed(rng_seed)
    buffer = make_buffer()
    state = np.random.randn(4).astype(np.float32)
    start = time.perf_counter()
    for n in lengths:
        for _ in range(n):
            buffer.add(state, 1, 1.0, state)
            if len(buffer) >= batch_size:
                buffer.sample(batch_size)
    return time.perf_counter() - start


def worker(a2c, seed, episodes):
    """One kit run as the side-by-side needs it: training, then the test episodes as
    train_actor_critic runs them (unrendered); one JSON line on stdout."""
    with contextlib.redirect_stdout(io.StringIO()):
        history, seconds, actor, _ = train_seed(a2c, seed, episodes)
        tests = a2c.run_actor(a2c.make_env(), actor, a2c.NUM_TEST_EPISODES, render=False, seed=seed + 1)
    print(json.dumps({"history": history.tolist(), "tests": tests, "seconds": seconds}))


def run_json(cmd):
    """Run one benchmark process and return the JSON line it prints last."""
    env = dict(os.environ, TF_CPP_MIN_LOG_LEVEL="2", TF_ENABLE_ONEDNN_OPTS="0", MPLBACKEND="Agg",
               SDL_VIDEODRIVER="dummy")
    res = subprocess.run([sys.executable, *map(str, cmd)], capture_output=True, text=True, env=env)
    if res.returncode != 0:
        sys.exit(f"bench_a2c.py: {' '.join(map(str, cmd[:1]))} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def summary(run):
    history = np.asarray(run["history"])
    at_200 = np.flatnonzero(history >= 200)
    return dict(first=int(at_200[0]) + 1 if len(at_200) else None, n200=len(at_200),
                last10=float(history[-10:].mean()), tests=run["tests"], seconds=run["seconds"])


def lockstep(a2c):
    """Repeat the original's fixed-batch updates (bench_a2c_original.py --lockstep) with the
    kit's classes; the kit's optimizers, then Adam with Keras' default epsilon."""
    import tempfile
    import tensorflow as tf
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "lockstep.npz"
        run = subprocess.run([sys.executable, ORIGINAL, "--lockstep", path], capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"bench_a2c.py: the original's lockstep run failed:\n{run.stderr[-3000:]}")
        d = dict(np.load(path))
    n_actor = int(d["n_actor"])
    print("### Lockstep: the kit's Actor and Critic against the original's, same initial weights, "
          f"{len(d['td_errors'])} updates on one fixed batch\n")
    print("| kit's optimizers | max TD error difference, last step | max weight difference "
          "/ max weight change (original) |")
    print("|---|---:|---:|")
    for name, epsilon in (("as in A2C.py", None), ("Adam(0.01), Keras' default epsilon 1e-7", 1e-7)):
        actor, critic = a2c.Actor(4, 2), a2c.Critic(4)
        if epsilon is not None:
            actor.optimizer = tf.keras.optimizers.Adam(.01, epsilon=epsilon)
            critic.optimizer = tf.keras.optimizers.Adam(.01, epsilon=epsilon)
        variables = actor.nn.weights + critic.nn.weights
        for i, v in enumerate(variables):
            v.assign(d[f"start{i}"])
        for _ in range(len(d["td_errors"])):
            td = critic.train_step(d["state"], d["reward"], d["state_next"])
            actor.train_step(d["state"], d["action"].astype(np.int32), td)
        td_diff = float(np.abs(td - d["td_errors"][-1]).max())
        worst = max(float(np.abs(v.numpy() - d[f"end{i}"]).max() /
                          np.abs(d[f"end{i}"] - d[f"start{i}"]).max()) for i, v in enumerate(variables))
        print(f"| {name} | {td_diff:.2g} | {worst:.2g} |")
    print(f"\n(actor: the first {n_actor} weight arrays; a ratio near 0 means the same updates)")


def side_by_side(args):
    from scipy.stats import mannwhitneyu
    rows = []
    for seed in args.seeds:
        original = summary(run_json([ORIGINAL, "--seed", seed, "--episodes", args.episodes]))
        kit = summary(run_json([Path(__file__).resolve(), "--worker", "--seed", seed,
                                "--episodes", args.episodes, "--a2c", args.a2c.resolve()]))
        rows.append((seed, original, kit))
        print(f"seed {seed}: original {original}, kit {kit}", file=sys.stderr, flush=True)
    if args.json_out:
        args.json_out.write_text(json.dumps([dict(seed=s, original=o, kit=k) for s, o, k in rows]))

    def cells(r):
        return (f"{r['first'] or '-'} | {r['n200']} | {r['last10']:.1f} | "
                f"{', '.join(f'{t:.0f}' for t in r['tests'])}")
    print(f"### A2C: the original (TF1) and the kit, {args.episodes} training episodes, "
          f"seeds {', '.join(map(str, args.seeds))}\n")
    print("| seed | original: first at 200 | at 200 | last-10 mean | test rewards "
          "| kit: first at 200 | at 200 | last-10 mean | test rewards |")
    print("|---:|---:|---:|---:|---|---:|---:|---:|---|")
    for seed, original, kit in rows:
        print(f"| {seed} | {cells(original)} | {cells(kit)} |")
    print("\n| measure | original median | kit median | Mann-Whitney U | p (two-sided) |")
    print("|---|---:|---:|---:|---:|")
    never = args.episodes + 1  # a run that never reaches 200 ranks after every run that does
    measures = [("first episode at 200 (never = %d)" % never, lambda r: r["first"] or never),
                ("episodes at 200", lambda r: r["n200"]), ("last-10 mean", lambda r: r["last10"]),
                ("mean test reward", lambda r: float(np.mean(r["tests"])))]
    for name, f in measures:
        a, b = [f(o) for _, o, _ in rows], [f(k) for _, _, k in rows]
        test = mannwhitneyu(a, b, alternative="two-sided")
        print(f"| {name} | {np.median(a):.1f} | {np.median(b):.1f} | {test.statistic:.1f} | "
              f"{test.pvalue:.2f} |")
    ratio = np.median([k["seconds"] / o["seconds"] for _, o, k in rows])
    print(f"\nTraining time, kit / original: median ratio {ratio:.2f} over {len(rows)} seeds.")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="default: 2 3 4 5 6 (1 to 10 with --side-by-side)")
    parser.add_argument("--side-by-side", action="store_true",
                        help="the original TF1 A2C.py against the kit's, same seeds")
    parser.add_argument("--json-out", type=Path, help="--side-by-side: also save the results here")
    parser.add_argument("--lockstep", action="store_true",
                        help="the kit's updates against the original's on one fixed batch")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--episodes", type=int, default=90)
    parser.add_argument("--long", type=int, default=0,
                        help="also train the first seed this many episodes (moving average 195)")
    parser.add_argument("--a2c", type=Path, default=PROBLEM / "A2C.py",
                        help="the A2C.py to benchmark (default: the reference, %(default)s)")
    args = parser.parse_args(argv)

    if args.worker:
        return worker(load_a2c(args.a2c.resolve()), args.seed, args.episodes)
    if args.lockstep:
        return lockstep(load_a2c(args.a2c.resolve()))
    if args.side_by_side:
        args.seeds = args.seeds or list(range(1, 11))
        return side_by_side(args)
    args.seeds = args.seeds or [2, 3, 4, 5, 6]
    a2c = load_a2c(args.a2c.resolve())
    os.chdir(PROBLEM)  # as `cd Problem_3 && python A2C.py` does

    rows, lengths0 = [], None
    for seed in args.seeds:
        with contextlib.redirect_stdout(io.StringIO()):  # the per-episode lines
            history, seconds, actor, lengths = train_seed(a2c, seed, args.episodes)
            test_env = a2c.make_env()
            tests = a2c.run_actor(test_env, actor, a2c.NUM_TEST_EPISODES, render=False, seed=seed + 1)
        lengths0 = lengths0 or lengths
        at_200 = next((i + 1 for i, r in enumerate(history) if r >= 200), None)
        rows.append((seed, history[-10:].mean(), tests, seconds, at_200, sum(lengths)))
        print(f"seed {seed}: last-10 mean {history[-10:].mean():.1f}, tests {tests}, "
              f"{seconds:.1f} s", file=sys.stderr, flush=True)

    print(f"### A2C reference, {args.episodes} training episodes per seed (CartPole-v0)\n")
    print("| seed | mean of last 10 episodes | test episodes | first episode at 200 "
          "| env steps | training time (s) |")
    print("|---:|---:|---|---:|---:|---:|")
    for seed, last10, tests, seconds, at_200, steps in rows:
        print(f"| {seed} | {last10:.1f} | {', '.join(f'{t:.0f}' for t in tests)} | "
              f"{at_200 or '-'} | {steps} | {seconds:.1f} |")
    n = len(rows)
    ok_last10 = sum(r[1] >= 100 for r in rows)
    ok_tests = sum(min(r[2]) >= 200 for r in rows)
    ok_time = sum(r[3] <= 120 for r in rows)
    print(f"\nBars: last-10 mean >= 100 on {ok_last10}/{n} seeds (bar 4/5): "
          f"{'pass' if ok_last10 >= 0.8 * n else 'FAIL'}; "
          f"all {a2c.NUM_TEST_EPISODES} test episodes reach 200 on {ok_tests}/{n} (bar 3/5): "
          f"{'pass' if ok_tests >= 0.6 * n else 'FAIL'} (at least one does on "
          f"{sum(max(r[2]) >= 200 for r in rows)}/{n}); "
          f"training <= 120 s on {ok_time}/{n}: {'pass' if ok_time == n else 'FAIL'}.\n")

    # The replay buffer against the original's np.vstack growth, on the first seed's episodes.
    ring = buffer_pattern_seconds(lambda: a2c.ReplayBuffer(a2c.MAX_REPLAY_BUFFER_SIZE, 4),
                                  lengths0, a2c.BATCH_SIZE)
    vstack = buffer_pattern_seconds(
        lambda: VStackBuffer(a2c.MAX_REPLAY_BUFFER_SIZE, 4, a2c.MAX_EP_STEPS), lengths0, a2c.BATCH_SIZE)
    train_s = rows[0][3]
    print(f"### Replay buffer: preallocated ring vs the original's per-step np.vstack "
          f"(seed {args.seeds[0]}: {sum(lengths0)} steps, {a2c.BATCH_SIZE}-sample batches)\n")
    print("| | original (np.vstack, np.random.choice) | ring buffer | speed-up |")
    print("|---|---:|---:|---:|")
    print(f"| buffer operations of one training run (s) | {vstack:.2f} | {ring:.2f} | "
          f"{vstack / ring:.1f}x |")
    print(f"| share of the {train_s:.0f} s training run | {vstack / train_s:.1%} | "
          f"{ring / train_s:.1%} | |")

    if args.long:
        with contextlib.redirect_stdout(io.StringIO()):
            history, seconds, _, _ = train_seed(a2c, args.seeds[0], args.long)
        moving = np.convolve(history, np.ones(100) / 100, mode="valid")
        solved = next((i + 100 for i, m in enumerate(moving) if m >= 195), None)
        print(f"\nSeed {args.seeds[0]}, {args.long} episodes ({seconds:.0f} s): the 100-episode moving "
              f"average first reaches 195 at episode {solved or 'never'}"
              f" (best {moving.max() if len(moving) else float('nan'):.1f}).")


if __name__ == "__main__":
    main()
