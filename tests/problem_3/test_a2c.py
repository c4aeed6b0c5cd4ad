"""Problem 3 (actor-critic on CartPole): the given code, and outcome checks of the Critic.

Tests without a part marker check the given code (Actor, replay buffer, training loop,
rendering, export, command lines) with stand-ins for the Critic; only the two end-to-end
runs of A2C.py need a real one (they skip until it is written). The checks of 3.v train
your Critic; the short training runs (3.vi) run it with the given Actor and training loop.

The probes that call your Critic (through kit.part) are in probes_p3.py; the checks are here,
their bars in bars_p3.py.
"""
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import kit
from kit import load, make_problem_dir, run_script
from problem_3 import bars_p3, probes_p3

STATE_DIM, ACTION_DIM = 4, 2
# the one format of A2C.py's episode lines, training and test alike
EPISODE_LINE = re.compile(r"^(Training|Test) episode +(\d+)/(\d+): reward +(-?\d+\.\d), +(\d+) steps(, failed)?$",
                          re.M)


def episode_lines(out, kind):
    """(k, n, reward, steps, failed) of each `kind` episode line printed."""
    return [(int(m[2]), int(m[3]), float(m[4]), int(m[5]), bool(m[6]))
            for m in EPISODE_LINE.finditer(out) if m[1] == kind]


def track_rows(gray):
    """Rows of a grey-level frame that are dark across at least 90% of its width: the
    cart-pole's track, a 1-pixel black line over the whole width of a white frame."""
    return np.flatnonzero((np.asarray(gray) < 200).mean(axis=1) >= .9)


def runnable_problem_dir(a2c, tmp_path):
    """make_problem_dir, for the end-to-end runs of A2C.py: they need a Critic, so they skip
    until it is written (in the starter kit)."""
    try:
        a2c.Critic(STATE_DIM).train_step(np.zeros((2, STATE_DIM)), np.zeros((2, 1)),
                                         np.zeros((2, STATE_DIM)))
    except NotImplementedError as exc:
        pytest.skip(f"runs A2C.py end to end once the Critic is written ({exc})")
    return make_problem_dir(tmp_path, 3)


class ScriptedEnv:
    """A stand-in environment: episode k lasts lengths[k] steps and ends as ends[k] says
    ('terminated', 'truncated' or 'both'); states count the steps taken."""

    def __init__(self, lengths, ends, interrupt_at=None):
        import gymnasium as gym
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self.action_space = gym.spaces.Discrete(ACTION_DIM)
        self.lengths, self.ends, self.interrupt_at = lengths, ends, interrupt_at
        self.episode, self.t, self.steps = -1, 0, 0
        self.render_mode = None

    def _obs(self):
        return np.full(STATE_DIM, self.steps, np.float32)

    def reset(self, seed=None):
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def step(self, action):
        assert action in (0, 1)
        if self.steps == self.interrupt_at:
            raise KeyboardInterrupt
        self.t, self.steps = self.t + 1, self.steps + 1
        last = self.t == self.lengths[self.episode]
        end = self.ends[self.episode] if last else None
        return self._obs(), 1.0, end in ("terminated", "both"), end in ("truncated", "both"), {}


class RecordingActor:
    def __init__(self):
        self.calls = []

    def get_action(self, state):
        return 1

    def train_step(self, state, action, td_error):
        self.calls.append((np.array(state), np.array(action), np.array(td_error)))


class RecordingCritic:
    """Returns a recognisable TD error so the test can see it reach the actor."""

    def __init__(self):
        self.calls = []

    def train_step(self, state, reward, state_next):
        self.calls.append((np.array(state), np.array(reward), np.array(state_next)))
        return np.arange(len(state), dtype=np.float32)[:, None]


# ----------------------------------------------------------------- given code: constants, Actor

def test_constants_as_in_the_handout(a2c):
    assert (a2c.NUM_EPISODES, a2c.MAX_EP_STEPS, a2c.GAMMA, a2c.NUM_TEST_EPISODES) == (90, 200, .6, 3)
    assert (a2c.BATCH_SIZE, a2c.MAX_REPLAY_BUFFER_SIZE, a2c.FAILURE_REWARD) == (1000, 10000, -10.)
    assert a2c.FROZEN_ACTOR_PATH == "frozen_actor.pb" and a2c.random_seed == 2
    assert a2c.make_env(a2c.ENV_ID).spec.max_episode_steps == 200


def test_actor_network_and_initialisation(a2c, tf):
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    hidden, out = actor.nn.layers
    assert hidden.kernel.shape == (STATE_DIM, 128) and out.kernel.shape == (128, ACTION_DIM)
    assert hidden.activation.__name__ == "relu" and out.activation.__name__ == "linear"
    np.testing.assert_allclose(hidden.bias.numpy(), .1)
    np.testing.assert_allclose(out.bias.numpy(), .1)
    w = np.concatenate([hidden.kernel.numpy().ravel(), out.kernel.numpy().ravel()])
    assert abs(w.mean()) < .01 and abs(w.std() - .1) < .01  # N(0, 0.1), 768 draws


def _policy_loss(tf, nn, state, action, td_error):
    """The Actor's loss, written out: -mean(log clip(pi(a|s), 1e-14, 1) * td_error)."""
    probs = tf.clip_by_value(tf.nn.softmax(nn(state)), 1e-14, 1.)
    log_pi_a = tf.gather(tf.math.log(probs), action[:, 0], axis=1, batch_dims=1)[:, None]
    return -tf.reduce_mean(log_pi_a * td_error), log_pi_a * td_error


def test_actor_train_step_is_one_adam_step_on_the_policy_gradient(a2c, tf):
    rng = np.random.default_rng(1)
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    state = rng.normal(size=(64, STATE_DIM)).astype(np.float32)
    action = rng.integers(0, ACTION_DIM, size=(64, 1)).astype(np.int32)
    td_error = rng.normal(size=(64, 1)).astype(np.float32)
    variables = actor.nn.trainable_variables
    before = [v.numpy() for v in variables]
    with tf.GradientTape() as policy_tape:
        loss, expected_v = _policy_loss(tf, actor.nn, tf.constant(state), tf.constant(action),
                                        tf.constant(td_error))
    grads = [g.numpy() for g in policy_tape.gradient(loss, variables)]

    # the original's TF1 AdamOptimizer epsilon: with Keras' default 1e-7 the updates differ from
    # the original's (dev/bench/bench_a2c.py --lockstep)
    assert float(actor.optimizer.epsilon) == 1e-8, f"Adam epsilon {actor.optimizer.epsilon}, not 1e-8"
    got = actor.train_step(state, action, td_error)
    np.testing.assert_allclose(np.asarray(got), expected_v.numpy(), rtol=1e-5, atol=1e-6)
    # Adam's first step, lr 0.01: -lr * g * sqrt(1 - beta2) / (sqrt(1 - beta2) * |g| + eps), with
    # the original's (TF1 AdamOptimizer's) eps = 1e-8
    c = np.sqrt(1 - .999)
    for b, g, v in zip(before, grads, variables):
        np.testing.assert_allclose(v.numpy() - b, -.01 * g * c / (c * np.abs(g) + 1e-8), atol=2e-6)


def test_actor_samples_from_its_softmax_policy(a2c, tf):
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    out = actor.nn.layers[1]
    out.kernel.assign(np.zeros((128, ACTION_DIM), np.float32))
    out.bias.assign(np.array([0., np.log(3.)], np.float32))  # pi = (0.25, 0.75)
    state = np.array([.1, -.2, .03, .4], np.float32)
    np.testing.assert_allclose(actor.action_probs(state[None]), [[.25, .75]], atol=1e-6)
    np.random.seed(0)
    actions = [actor.get_action(state) for _ in range(3000)]
    assert set(actions) == {0, 1} and all(type(a) is int for a in actions[:5])
    assert abs(np.mean(actions) - .75) < 4 * np.sqrt(.75 * .25 / 3000)
    # with random weights, action_probs is the softmax of the network
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    states = np.random.default_rng(2).normal(size=(8, STATE_DIM)).astype(np.float32)
    np.testing.assert_allclose(actor.action_probs(states), tf.nn.softmax(actor.nn(states)).numpy(),
                               rtol=1e-5, atol=1e-7)


def load_frozen_graph(tf, path, output="actor_outputs:0"):
    graph_def = tf.compat.v1.GraphDef()
    graph_def.ParseFromString(path.read_bytes())
    wrapped = tf.compat.v1.wrap_function(
        lambda: tf.compat.v1.import_graph_def(graph_def, name=""), [])
    return graph_def, wrapped.prune("actor_state_input:0", output)


def test_export_writes_a_frozen_graph_that_matches_the_actor(a2c, tf, tmp_path):
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    # train a little so the exported weights are not the initial ones
    rng = np.random.default_rng(3)
    state = rng.normal(size=(32, STATE_DIM)).astype(np.float32)
    actor.train_step(state, rng.integers(0, 2, (32, 1)), rng.normal(size=(32, 1)))
    path = tmp_path / "frozen_actor.pb"
    actor.export(str(path))
    graph_def, frozen = load_frozen_graph(tf, path)
    ops = {n.op for n in graph_def.node}
    assert not ops & {"VarHandleOp", "ReadVariableOp", "VariableV2"}, f"not frozen: {ops}"
    states = rng.normal(size=(16, STATE_DIM)).astype(np.float32)
    np.testing.assert_allclose(frozen(tf.constant(states)).numpy(), actor.nn(states).numpy(),
                               rtol=1e-5, atol=1e-6)
    # the original's output node (the next homework's verification reads it) is there too
    _, original = load_frozen_graph(tf, path, "sequential/actor_outputs/BiasAdd:0")
    np.testing.assert_allclose(original(tf.constant(states)).numpy(), actor.nn(states).numpy(),
                               rtol=1e-5, atol=1e-6)


# ----------------------------------------------------------------- given code: replay buffer

def test_replay_buffer_keeps_the_last_transitions_in_place(a2c):
    buf = a2c.ReplayBuffer(5, STATE_DIM)
    arrays = [buf.states, buf.actions, buf.rewards, buf.states_next]
    addresses = [a.ctypes.data for a in arrays]
    for k in range(12):
        buf.add(np.full(STATE_DIM, k), k % 2, float(k), np.full(STATE_DIM, k + .5))
        assert len(buf) == min(k + 1, 5)
    assert [a.ctypes.data for a in (buf.states, buf.actions, buf.rewards, buf.states_next)] == addresses
    states, actions, rewards, states_next = buf.sample(5)
    assert states.shape == (5, STATE_DIM) and actions.shape == (5, 1) and rewards.shape == (5, 1)
    assert states_next.shape == (5, STATE_DIM) and actions.dtype.kind == "i"
    assert sorted(rewards[:, 0]) == [7., 8., 9., 10., 11.]  # the last five, each once
    np.testing.assert_array_equal(states[:, 0], rewards[:, 0])  # rows stay whole transitions
    np.testing.assert_array_equal(states_next[:, 0], rewards[:, 0] + .5)
    np.testing.assert_array_equal(actions[:, 0], rewards[:, 0] % 2)


def test_replay_buffer_samples_uniformly_without_replacement(a2c):
    buf = a2c.ReplayBuffer(40, 1)
    for k in range(60):  # wraps around: holds transitions 20..59
        buf.add([k], 0, float(k), [k])
    np.random.seed(0)
    counts = np.zeros(60)
    for _ in range(2000):
        _, _, rewards, _ = buf.sample(10)
        assert len(set(rewards[:, 0])) == 10
        np.add.at(counts, rewards[:, 0].astype(int), 1)
    assert counts[:20].sum() == 0
    expected = 2000 * 10 / 40
    chi2 = ((counts[20:] - expected) ** 2 / expected).sum()
    assert chi2 < 80, f"chi-square {chi2:.1f} with 39 degrees of freedom: not uniform"


# ----------------------------------------------------------------- given code: training loop

def test_failure_reward_only_when_the_episode_terminates(a2c, capsys):
    env = ScriptedEnv(lengths=[3, 4, 2], ends=["terminated", "truncated", "both"])
    buf = a2c.ReplayBuffer(100, STATE_DIM)
    history = a2c.train(env, RecordingActor(), RecordingCritic(), num_episodes=3, batch_size=50,
                        replay_buffer=buf)
    f = a2c.FAILURE_REWARD
    np.testing.assert_array_equal(buf.rewards[:9, 0], [1, 1, f, 1, 1, 1, 1, 1, f])
    np.testing.assert_array_equal(history, [2 + f, 4, 1 + f])
    # (s, a, s') as observed: s' of one step is s of the next within an episode
    np.testing.assert_array_equal(buf.states[:3, 0], [0, 1, 2])
    np.testing.assert_array_equal(buf.states_next[:3, 0], [1, 2, 3])
    np.testing.assert_array_equal(buf.actions[:9, 0], 1)
    # one line per episode, saying the reward, the steps and whether it failed
    out = capsys.readouterr().out
    assert episode_lines(out, "Training") == [(1, 3, 2 + f, 3, True), (2, 3, 4., 4, False),
                                              (3, 3, 1 + f, 2, True)], out
    assert "FAILURE_REWARD" in out.splitlines()[0], "the first line says what the rewards count"


def test_training_starts_once_a_batch_is_stored(a2c, capsys):
    env = ScriptedEnv(lengths=[6, 6], ends=["truncated", "terminated"])
    actor, critic = RecordingActor(), RecordingCritic()
    a2c.train(env, actor, critic, num_episodes=2, batch_size=4, buffer_size=8)
    assert len(critic.calls) == len(actor.calls) == 12 - 4 + 1
    out = capsys.readouterr().out
    assert out.count("training starts (episode 1)") == 1 and "Not trained" not in out, out
    for (s, r, s2), (sa, a, td) in zip(critic.calls, actor.calls):
        assert s.shape == s2.shape == (4, STATE_DIM) and r.shape == a.shape == (4, 1)
        np.testing.assert_array_equal(sa, s)                    # the same batch for both
        np.testing.assert_array_equal(td[:, 0], np.arange(4))   # the critic's TD errors
        np.testing.assert_array_equal(s2[:, 0], s[:, 0] + 1)    # whole transitions
    # the buffer keeps the last 8: the last batch comes from steps 4..11
    assert critic.calls[-1][0][:, 0].min() >= 4


def test_a_run_too_short_to_train_says_so(a2c, capsys):
    env = ScriptedEnv(lengths=[3, 4], ends=["terminated", "truncated"])
    actor, critic = RecordingActor(), RecordingCritic()
    a2c.train(env, actor, critic, num_episodes=2, batch_size=50)
    assert not critic.calls and not actor.calls
    out = capsys.readouterr().out
    assert "Not trained" in out and "holds 50 transitions" in out and "stored 7" in out, out
    assert "training starts (" not in out


def test_ctrl_c_stops_training_and_keeps_the_finished_episodes(a2c, capsys):
    env = ScriptedEnv(lengths=[3, 3, 3, 3], ends=["terminated"] * 4, interrupt_at=7)
    history = a2c.train(env, RecordingActor(), RecordingCritic(), num_episodes=4, batch_size=50)
    assert len(history) == 2
    assert "interrupted" in capsys.readouterr().out


def test_run_actor_prints_and_returns_episode_rewards(a2c, capsys):
    env = ScriptedEnv(lengths=[5, 2], ends=["truncated", "terminated"])
    rewards = a2c.run_actor(env, RecordingActor(), 2, render=False)
    assert rewards == [5., 2.]  # the environment's own rewards: no failure penalty here
    out = capsys.readouterr().out
    # the training lines' format, and a line saying test rewards have no penalty
    assert episode_lines(out, "Test") == [(1, 2, 5., 5, False), (2, 2, 2., 2, True)], out
    assert "no failure penalty" in out.splitlines()[0], out


def test_half_size_frames_average_areas_and_keep_the_track(a2c):
    """Halving a frame averages 2x2 blocks (as Pillow's Image.reduce(2) does), so the
    1-pixel track line of a real CartPole frame survives as a grey line."""
    from PIL import Image
    env = a2c.make_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    rows = track_rows(frame.mean(axis=2))
    assert len(rows) == 1, f"the test expects one track row in CartPole's frame, found {rows}"
    half = np.asarray(a2c.half_size(frame))
    expected = np.asarray(Image.fromarray(frame).reduce(2))
    assert half.shape == expected.shape and half.dtype == np.uint8
    assert np.abs(half.astype(int) - expected).max() <= 1
    assert list(track_rows(half.mean(axis=2))) == [rows[0] // 2], "the track line is lost"


# ----------------------------------------------------------------- given code: options, rendering

def test_bad_options_give_clear_errors_before_training(a2c, capsys, monkeypatch):
    with pytest.raises(SystemExit) as exc:
        a2c.parse_args(["--render", "sideways"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        a2c.parse_args(["--episodes", "0"])
    assert exc.value.code == 2
    # an unknown environment stops before any network is built
    monkeypatch.setattr(a2c, "Critic", None)
    with pytest.raises(SystemExit) as exc:
        a2c.main(["--env", "NoSuchEnv-v0", "--render", "none"])
    assert "NoSuchEnv-v0" in str(exc.value.code) and "cannot make" in str(exc.value.code)


def test_render_modes_without_a_display(a2c, monkeypatch, capsys):
    monkeypatch.setattr(a2c, "has_display", lambda: False)
    assert a2c.resolve_render("auto") == "gif"
    assert a2c.resolve_render("none") == "none"
    with pytest.raises(SystemExit) as exc:
        a2c.resolve_render("window")
    assert "display" in str(exc.value.code)
    monkeypatch.setattr(a2c, "gif_writer", lambda: None)
    assert a2c.resolve_render("auto") == "none"
    assert "Pillow" in capsys.readouterr().out
    monkeypatch.setattr(a2c, "has_display", lambda: True)
    assert a2c.resolve_render("auto") == "window"


def test_test_episodes_become_a_gif_and_failures_only_warn(a2c, tmp_path, monkeypatch, capsys):
    from PIL import Image
    gif = tmp_path / "plots" / "p3_test_episodes.gif"
    monkeypatch.setattr(a2c, "TEST_GIF_PATH", str(gif))
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    a2c.run_test_episodes(actor, a2c.ENV_ID, "gif", seed=0)
    with Image.open(gif) as im:
        assert im.n_frames > 3 * 4  # three episodes of at least 8 steps, every other frame
        assert len(track_rows(im.convert("L"))) == 1, "the GIF lost the cart's track line"
    assert len(episode_lines(capsys.readouterr().out, "Test")) == a2c.NUM_TEST_EPISODES

    def broken(*args, **kwargs):
        raise RuntimeError("no video device")
    monkeypatch.setattr(a2c, "run_actor", broken)
    a2c.run_test_episodes(actor, a2c.ENV_ID, "none", seed=0)
    assert "no video device" in capsys.readouterr().out


def test_cartpole_test_script_writes_a_gif(tmp_path):
    """Run from the kit's root (`python Problem_3/cartpole-test.py`): the GIF still goes to the
    kit's plots/ (paths are relative to the script's folder), with the track line in it."""
    from PIL import Image
    root = tmp_path / "kit"
    make_problem_dir(root, 3)
    res = run_script(root, ["Problem_3/cartpole-test.py", "--episodes", "2", "--render", "gif"],
                     timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stderr == "", f"start-up noise: {res.stderr[:500]}"
    lines = re.findall(r"^Episode (\d+)/2: reward +(\d+\.\d), +(\d+) steps(, failed)?$", res.stdout, re.M)
    rewards = [float(r) for _, r, _, _ in lines]
    assert len(lines) == 2 and all(8 <= float(r) <= 200 and float(r) == int(n) for _, r, n, _ in lines), \
        res.stdout
    assert not (tmp_path / "plots").exists(), "the GIF went above the kit"
    with Image.open(root / "plots" / "cartpole-test.gif") as im:
        assert im.n_frames >= sum(rewards) // 2
        assert len(track_rows(im.convert("L"))) == 1, "the GIF lost the cart's track line"


def test_cartpole_test_script_bad_input(tmp_path):
    cwd = make_problem_dir(tmp_path, 3)
    res = run_script(cwd, ["cartpole-test.py", "--env", "NoSuchEnv-v0"], timeout=120)
    assert res.returncode != 0 and "NoSuchEnv-v0" in res.stderr and "Traceback" not in res.stderr
    res = run_script(cwd, ["cartpole-test.py", "--render", "window"], timeout=120)
    assert res.returncode == 2 and "display" in res.stderr
    # no GIF writer at all: a note, not a crash
    blocker = tmp_path / "blocked"
    for name in ("PIL", "imageio"):
        (blocker / name).mkdir(parents=True)
        (blocker / name / "__init__.py").write_text(f"raise ImportError('{name} blocked')\n")
    env = dict(kit.script_env(), PYTHONPATH=str(blocker))
    res = subprocess.run([sys.executable, "cartpole-test.py", "--episodes", "1", "--render", "gif"],
                         cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "Pillow" in res.stdout, res.stdout + res.stderr


@pytest.mark.slow
def test_a2c_script_trains_plots_tests_and_exports(a2c, tmp_path, tf):
    """`python Problem_3/A2C.py` from the kit's root (outputs must not land above the kit,
    nor frozen_actor.pb in the root): every output goes where `cd Problem_3` puts it."""
    from PIL import Image
    root = tmp_path / "kit"
    cwd = runnable_problem_dir(a2c, root)
    res = run_script(root, ["Problem_3/A2C.py", "--episodes", "3", "--seed", "1", "--render", "gif"],
                     timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert res.stderr == "", f"start-up noise: {res.stderr[:500]}"
    assert [k for k, *_ in episode_lines(res.stdout, "Training")] == [1, 2, 3], res.stdout
    assert len(episode_lines(res.stdout, "Test")) == 3, res.stdout
    assert (root / "plots" / "p3_reward_history.png").stat().st_size > 1000
    with Image.open(root / "plots" / "p3_test_episodes.gif") as im:
        assert im.n_frames > 1
    _, frozen = load_frozen_graph(tf, cwd / "frozen_actor.pb")
    assert frozen(tf.zeros((2, STATE_DIM))).shape == (2, ACTION_DIM)
    assert not (root / "frozen_actor.pb").exists() and not (tmp_path / "plots").exists()
    assert "plots/p3_reward_history.png" in res.stdout.replace("\\", "/"), res.stdout


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process")
def test_a2c_script_ctrl_c_still_plots_tests_and_exports(a2c, tmp_path):
    cwd = runnable_problem_dir(a2c, tmp_path)
    proc = subprocess.Popen([sys.executable, "A2C.py", "--episodes", "100000", "--render", "none"],
                            cwd=cwd, env=kit.script_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines, deadline = [], time.monotonic() + 120
    try:
        for line in proc.stdout:  # wait until training is under way
            lines.append(line)
            if EPISODE_LINE.match(line.rstrip("\n")) or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()
    out = "".join(lines) + out
    assert proc.returncode == 0, out[-3000:]
    assert "training interrupted" in out and len(episode_lines(out, "Test")) == 3, out[-3000:]
    assert (tmp_path / "plots" / "p3_reward_history.png").is_file()
    assert (cwd / "frozen_actor.pb").is_file()


# ----------------------------------------------------------------- graded outcome checks (Critic)
# Part 3.v: the probes that call it are in probes_p3.py, the checks here, their bars in
# bars_p3.py; dev/bench/sweep_a2c_critic.py runs the measurements below on reasonable critics
# (docs/thresholds.md, Problem 3).
GAMMA = .6              # the handout's discount (A2C.py's given GAMMA, see test_constants_as_in_the_handout)


def _transitions(n, seed):
    rng = np.random.default_rng(seed)
    state = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    state_next = (state + .3 * rng.normal(size=(n, STATE_DIM))).astype(np.float32)
    reward = rng.choice([1., -10.], p=[.9, .1], size=(n, 1)).astype(np.float32)
    return state, reward, state_next


def loss_drop_batch():
    """One fixed batch whose reward is a step function of the cart position (1, or -10 beyond 1)
    and s' is s plus a little noise, so a smooth value function with small TD errors exists."""
    rng = np.random.default_rng(1)
    state = rng.normal(size=(128, STATE_DIM)).astype(np.float32)
    state_next = (state + .1 * rng.normal(size=state.shape)).astype(np.float32)
    reward = np.where(state[:, :1] > 1, -10., 1.).astype(np.float32)
    return state, reward, state_next


def loss_drop(td_errors):
    """(first, mean of the last 10) mean squared TD errors of a run of train_steps."""
    losses = [float(np.mean(np.square(np.asarray(td)))) for td in td_errors]
    return losses[0], float(np.mean(losses[-10:]))


# The constant reward is drawn per grading from this range (a value network that starts at a
# known target earns nothing); dev/bench/sweep_a2c_critic.py measures at both ends.
CONSTANT_REWARDS = (.8, 1.2)


def constant_reward_batch(reward=1.):
    """64 states with the same reward at every step (the test trains with s' = s)."""
    state = np.random.default_rng(2).normal(size=(64, STATE_DIM)).astype(np.float32)
    return state, np.full((64, 1), reward, np.float32)


def constant_reward(start_values, rng):
    """A reward from CONSTANT_REWARDS whose target r / (1 - GAMMA) lies at least
    4 x VALUE_TOLERANCE from every starting value V(s): reaching it takes training."""
    start = np.asarray(start_values, np.float64)
    for _ in range(100):
        reward = float(rng.uniform(*CONSTANT_REWARDS))
        if np.abs(start - reward / (1 - GAMMA)).min() > 4 * bars_p3.VALUE_TOLERANCE:
            return reward
    return None


def measure_loss_drop(critic, steps=400):
    """loss_drop of `critic` trained on loss_drop_batch, in this process: for
    dev/bench/sweep_a2c_critic.py (the test runs the same through kit.part)."""
    return loss_drop(probes_p3.train_repeatedly(critic, *loss_drop_batch(), steps))


def measure_constant_reward(critic, reward=1., steps=1000):
    """V(s) of constant_reward_batch(reward) after training, in this process (the sweep, as above)."""
    return np.asarray(probes_p3.train_on_constant_reward(critic, *constant_reward_batch(reward), steps),
                      np.float64)


@pytest.mark.part("3.v", points=1)
def test_critic_value_network_and_td_error_shapes():
    with kit.explain("Problem 3 (v): the Critic's value network self.nn must map a batch of states "
                     "(batch_size x 4) to one value V(s) per state (batch_size x 1), and train_step "
                     "must return one TD error per transition (batch_size x 1) and train self.nn."):
        state, reward, state_next = _transitions(37, 0)
        got = kit.part("3.v").call(probes_p3.values_around_a_step, 0, state, reward, state_next)
        before, after = (np.asarray(got[k], np.float64) for k in ("before", "after"))
        td_error = np.asarray(got["td_error"])
        assert before.shape == (37, 1), f"self.nn on 37 states returned shape {before.shape}, expected (37, 1)"
        assert td_error.shape == (37, 1), \
            f"train_step on 37 transitions returned shape {td_error.shape}, expected (37, 1)"
        assert np.all(np.isfinite(td_error)), "train_step returned NaN or infinite TD errors"
        # A value of the right shape that training never changes is not a Critic.
        assert after.shape == before.shape and np.abs(after - before).max() > 0, (
            "one train_step left self.nn's values V(s) unchanged: it must update the value "
            "network's weights (the given train_step trains self.nn's trainable variables)")


@pytest.mark.part("3.v", points=1)
def test_critic_loss_falls_on_a_fixed_batch():
    with kit.explain("Problem 3 (v): training the Critic on one fixed batch of transitions "
                     "(train_step, 400 times) must reduce its squared TD error (Eq. 16)."):
        td_errors = kit.part("3.v").call(probes_p3.fixed_batch_td_errors, 0, *loss_drop_batch(), 400)
        first, last = loss_drop(td_errors)
        assert last < bars_p3.LOSS_DROP_BAR * first, (
            f"the mean squared TD error went from {first:.3g} to {last:.3g} (mean of the last 10 "
            f"steps) in 400 steps; it must fall below {bars_p3.LOSS_DROP_BAR} x {first:.3g}")


@pytest.mark.part("3.v", points=2)
def test_critic_learns_the_value_of_a_constant_reward():
    with kit.explain("Problem 3 (v): with the same reward r at every step and s' = s, the Critic "
                     "trained with train_step must learn the reward-to-go V(s) = r / (1 - GAMMA) "
                     "(where the TD error of Eq. 14 is zero), from wherever its network starts."):
        w = kit.part("3.v")
        state, _ = constant_reward_batch()
        start = np.asarray(w.call(probes_p3.start_critic, 0, state), np.float64)
        assert start.shape == (len(state), 1) and np.all(np.isfinite(start)), (
            f"self.nn on {len(state)} states returned {start.shape} values, expected finite "
            f"({len(state)}, 1)")
        reward = constant_reward(start, kit.hidden_rng("constant-reward"))
        assert reward is not None, (
            f"the new Critic's V(s) lies in [{start.min():.3f}, {start.max():.3f}], across every "
            f"target r / (1 - GAMMA) for r in {list(CONSTANT_REWARDS)}: it must start from the "
            "network's own initial weights, not from a value set in advance")
        target = reward / (1 - GAMMA)
        value = np.asarray(w.call(probes_p3.kept_constant_reward_values, *constant_reward_batch(reward),
                                  1000), np.float64)
        assert value.shape == start.shape and np.abs(value - target).max() < bars_p3.VALUE_TOLERANCE, (
            f"with reward {reward:.3f}, after 1000 train_steps V(s) lies in [{value.min():.3f}, "
            f"{value.max():.3f}] (it started in [{start.min():.3f}, {start.max():.3f}]), not within "
            f"{bars_p3.VALUE_TOLERANCE} of {reward:.3f} / (1 - GAMMA) = {target:.3f}")


@pytest.mark.part("3.v", points=1)
def test_critic_step_treats_the_next_value_as_a_label():
    with kit.explain("Problem 3 (v): train_step must follow the gradient of the squared TD error "
                     "with V(s') held fixed as a label (Eq. 15: no gradient through V(s'), "
                     "tf.stop_gradient), only through V(s)."):
        # With V(s) = s @ kernel and plain SGD, one step moves the kernel by -lr times the
        # gradient followed; the two gradients below are computed here in closed form.
        rng = np.random.default_rng(3)
        state = rng.normal(size=(16, STATE_DIM)).astype(np.float32)
        state_next = rng.normal(size=(16, STATE_DIM)).astype(np.float32)
        reward = rng.choice([1., -10.], p=[.8, .2], size=(16, 1)).astype(np.float32)
        kernel = rng.normal(0, .5, (STATE_DIM, 1)).astype(np.float32)
        lr = 1e-3
        got = kit.part("3.v").call(probes_p3.linear_value_step, 0, state, reward, state_next, kernel, lr)
        s, s2, k = (np.asarray(a, np.float64) for a in (state, state_next, kernel))
        td = reward + GAMMA * s2 @ k - s @ k
        td_got = np.asarray(got["td_error"], np.float64).reshape(-1, 1)
        assert np.allclose(td_got, td, atol=bars_p3.TD_ERROR_TOL), (
            f"TD errors {np.round(td_got[:3, 0], 4).tolist()}..., expected r + GAMMA V(s') - V(s) = "
            f"{np.round(td[:3, 0], 4).tolist()}...")
        followed = ((k - np.asarray(got["kernel"], np.float64)) / lr).ravel()
        semi = (-2 * (td * s).mean(axis=0))                    # V(s') a label
        full = (2 * (td * (GAMMA * s2 - s)).mean(axis=0))      # gradient through V(s') too
        # A loss summed instead of averaged scales the gradient: compare directions.
        scale = float(followed @ semi) / float(semi @ semi)
        rel = np.linalg.norm(followed - scale * semi) / np.linalg.norm(semi) if scale > 0 else np.inf
        assert rel < bars_p3.SEMI_GRADIENT_REL, (
            f"the step followed the gradient {np.round(followed, 3).tolist()}; with V(s') a label "
            f"the gradient is {np.round(semi, 3).tolist()} (up to a positive scale), with the "
            f"gradient flowing through V(s') too it would be {np.round(full, 3).tolist()}")


def short_run_margin(trained, baseline):
    """What the trained policy's mean test reward must beat the random one's by:
    bars_p3.SHORT_RUN_MARGIN, or bars_p3.SHORT_RUN_STANDARD_ERRORS standard errors of the
    difference where that is more."""
    errors = bars_p3.SHORT_RUN_STANDARD_ERRORS
    return max(bars_p3.SHORT_RUN_MARGIN,
               errors * np.hypot(np.std(trained), np.std(baseline)) / np.sqrt(len(trained)))


def short_run(a2c, seed, make_critic=None):
    """probes_p3.short_run_rewards and its margin, in this process: for
    dev/bench/sweep_a2c_critic.py (the test runs it through kit.part)."""
    trained, baseline = probes_p3.short_run_rewards(a2c, seed, make_critic)
    return trained, baseline, short_run_margin(trained, baseline)


def policy_rewards(layers, seed, episodes=20):
    """Test rewards (+1 per step, 200 steps at most) of the policy softmax(network(s)) of a
    described actor network (dense_numpy), and of a random policy, on the same initial states:
    run here, with actions drawn here."""
    import warnings

    import gymnasium as gym

    from problem_3 import dense_numpy
    rng = np.random.default_rng(seed)
    env_seed = int(rng.integers(2 ** 31))
    results = []
    for act in (lambda s: _sample(rng, dense_numpy.forward(layers, s[None, :])[0][0]),
                lambda s: int(rng.integers(ACTION_DIM))):
        with warnings.catch_warnings():  # the handout's CartPole-v0 (200 steps), as a2c_utils.make_env
            warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date")
            env, rewards = gym.make("CartPole-v0"), []
        for episode in range(episodes):
            state, _ = env.reset(seed=env_seed if episode == 0 else None)
            total = 0.
            for _ in range(200):
                state, reward, terminated, truncated, _ = env.step(act(np.asarray(state, np.float64)))
                total += reward
                if terminated or truncated:
                    break
            rewards.append(total)
        env.close()
        results.append(rewards)
    return results


def _sample(rng, logits):
    p = np.exp(logits - logits.max())
    return int(rng.choice(len(p), p=p / p.sum()))


@pytest.mark.e2e("3.vi", causes=("3.v",))
def test_short_training_runs_beat_a_random_policy():
    """Short seeded runs (probes_p3.train_short: 2000 steps of the given loop and Actor,
    batches of 256; the grader runs them in the repository's A2C.py with only the submission's
    Critic regions) with the submitted Critic, which must have been trained (its train_step
    called, its weights moved); the trained Actor's network comes back and its 20 test
    episodes, against a random policy's, run here (policy_rewards). The given actor
    sometimes collapses onto one action, whatever the critic, so a run may fail by bad luck:
    one of up to three seeded runs must beat a random policy by short_run_margin."""
    from problem_3 import dense_numpy
    w = kit.part("3.vi")
    results = []
    for seed in (1, 2, 3):
        missing = failed = None
        try:
            run = w.call(probes_p3.short_run, seed)
        except NotImplementedError as exc:
            missing = getattr(exc, "message", str(exc))
        except (kit.SubmissionRaised, kit.PartFailed) as exc:
            failed = kit.failure_text(exc, f"Problem 3 (vi): the short training run (seed {seed}) "
                                           "with your Critic must run to its end.")
        if missing:  # failed outside the except block: one message, no chained traceback
            pytest.fail(f"Problem 3 (vi): the training run needs the Critic: {missing}", pytrace=False)
        if failed:
            pytest.fail(failed, pytrace=False)
        if not run["critic_weights"] or run["critic_steps"] == 0 or not run["critic_moved"] > 0:
            pytest.fail("Problem 3 (vi): the training run must train the Critic: its train_step was "
                        f"called {run['critic_steps']} times and its value network's weights "
                        + ("moved by at most {:.3g}".format(run["critic_moved"]) if run["critic_weights"]
                           else "are none (self.nn has no weights)"), pytrace=False)
        layers = run["actor"]
        if not dense_numpy.supported(layers):
            pytest.fail("Problem 3 (vi): the Actor's network must stay as given (a stack of Dense "
                        f"layers); it has {dense_numpy.why_unsupported(layers)}", pytrace=False)
        trained, baseline = policy_rewards(layers, kit.hidden_seed(f"test-episodes-{seed}"))
        margin = short_run_margin(trained, baseline)
        results.append(f"seed {seed}: trained policy {np.mean(trained):.1f}, random "
                       f"{np.mean(baseline):.1f}, margin needed {margin:.1f}")
        if np.mean(trained) > np.mean(baseline) + margin:
            return
    pytest.fail(f"Problem 3 (vi): no short training run ({probes_p3.SHORT_RUN_STEPS} steps) beat a "
                "random policy over 20 test episodes:\n" + "\n".join(results), pytrace=False)
