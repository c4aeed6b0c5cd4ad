"""Problem 3 (v), grader-only: the Critic's TD error and its semi-gradient update, checked
against computations made here from the critic's own network (they reveal the solution,
so this file is not shipped), and the starter kit's stubbed Critic."""
import importlib.util

import numpy as np
import pytest

import kit
from kit import load

STATE_DIM = 4


def _transitions(n, seed):
    rng = np.random.default_rng(seed)
    state = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    state_next = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    reward = rng.choice([1., -10.], p=[.8, .2], size=(n, 1)).astype(np.float32)
    return state, reward, state_next


def _values(critic, states):
    return np.asarray(critic.nn(states), np.float64).reshape(len(states), 1)


def _flat(variables):
    return np.concatenate([np.asarray(v).ravel() for v in variables])


part_v = kit.load_part(3, "A2C", "3.v")


def _new_critic(seed=0):
    import keras
    keras.utils.set_random_seed(seed)
    return part_v.Critic(STATE_DIM)


@pytest.mark.part("3.v", points=2)
def test_td_error_is_reward_plus_discounted_next_value_minus_value():
    with kit.explain("Problem 3 (v): train_step must return the TD error of Eq. (14), "
                     "r + GAMMA * V(s') - V(s), from the value network before its update, one per "
                     "transition (batch_size x 1)."):
        critic = _new_critic()
        # make V vary strongly with the state, so each term of the TD error is visible
        for v in critic.nn.trainable_variables:
            v.assign(np.random.default_rng(5).normal(0, .5, v.shape).astype(np.float32))
        state, reward, state_next = _transitions(50, 0)
        v, v_next = _values(critic, state), _values(critic, state_next)
        assert np.std(v) > .3 and np.std(v_next) > .3, "the test needs V(s) that varies with s"
        expected = reward + part_v.GAMMA * v_next - v   # Eq. (14), with the network before the step
        td_error = np.asarray(critic.train_step(state, reward, state_next))
        assert td_error.shape == (50, 1), \
            f"train_step on 50 transitions returned shape {td_error.shape}, expected (50, 1)"
        err = np.abs(td_error - expected)
        worst = int(err.argmax())
        assert err.max() <= 1e-4 + 1e-4 * np.abs(expected).max(), (
            f"transition {worst}: r = {reward[worst, 0]:g}, V(s) = {v[worst, 0]:.4f}, "
            f"V(s') = {v_next[worst, 0]:.4f}: expected TD error {expected[worst, 0]:.4f}, got "
            f"{td_error[worst, 0]:.4f} ({int((err > 1e-3).sum())} of 50 transitions differ)")


@pytest.mark.part("3.v", points=2)
def test_train_step_is_a_semi_gradient_step(tf):
    """With plain SGD in place of Adam, one train_step must move the parameters along
    -grad of sum (r + GAMMA * V(s') - V(s))^2 with V(s') held constant (any positive scale:
    a mean, a sum or half of either), and not along the full gradient through V(s')."""
    with kit.explain("Problem 3 (v): the Critic's update must be a gradient step on the squared TD "
                     "error (Eq. 16), with V(s') held fixed as part of the label y (Eq. 15)."):
        critic = _new_critic()
        assert hasattr(critic, "optimizer"), \
            "the given train_step applies self.optimizer, and the Critic has none"
        critic.optimizer = tf.keras.optimizers.SGD(1e-3)
        state, reward, state_next = _transitions(64, 1)
        variables = critic.nn.trainable_variables
        before = _flat(variables)

        def gradient(semi):
            with tf.GradientTape() as tape:
                v_next = critic.nn(state_next)
                if semi:
                    v_next = tf.stop_gradient(v_next)
                loss = tf.reduce_sum(tf.square(reward + part_v.GAMMA * v_next - critic.nn(state)))
            return _flat(tape.gradient(loss, variables))

        semi, full = gradient(True), gradient(False)
        cos = lambda a, b: float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
        assert cos(semi, full) < .95, "the test's data must tell the two gradients apart"
        critic.train_step(state, reward, state_next)
        step = _flat(variables) - before
        assert np.linalg.norm(step) > 0, "train_step did not change the value network's weights"
        assert cos(step, -semi) > .999, (
            f"the update is not a gradient step on the squared TD error with V(s') fixed: its "
            f"cosine with that step is {cos(step, -semi):.3f} (1 expected), with the step that also "
            f"differentiates through V(s') {cos(step, -full):.3f}")


def _load_make_starter():
    if not (kit.REPO_ROOT / "tools" / "make_starter.py").is_file():
        pytest.skip("tools/make_starter.py is not in this checkout")
    return kit.load_tool("make_starter")


def test_starter_critic_fails_naming_its_part(tmp_path, tf):
    """The starter kit's A2C.py: no solution line left, the Actor works, each Critic region
    raises naming part 3 (v), and `python A2C.py` says so."""
    make_starter = _load_make_starter()
    source = (kit.REPO_ROOT / "Problem_3" / "A2C.py").read_text(encoding="utf-8")
    starter, regions = make_starter.strip_source(source, "Problem_3/A2C.py")
    assert [r.label for r in regions] == ["Problem 3 (v)"] * len(regions) and len(regions) >= 2
    assert all(r.can_raise for r in regions)
    starter_lines = {line.strip() for line in starter.splitlines()}
    leaked = [line for line in make_starter.solution_lines(source) if line in starter_lines]
    assert not leaked, f"solution lines left in the starter A2C.py: {leaked}"
    path = tmp_path / "A2C.py"
    path.write_text(starter, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("p3_A2C_starter", path)
    stub = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(stub)

    actor = stub.Actor(STATE_DIM, 2)
    assert actor.get_action(np.zeros(STATE_DIM, np.float32)) in (0, 1)
    with pytest.raises(NotImplementedError, match=r"Problem 3 \(v\)"):
        stub.Critic(STATE_DIM)
    # the second region raises too, even with a value network in place
    critic = stub.Critic.__new__(stub.Critic)
    critic.state_dim, critic.nn = STATE_DIM, load(3, "A2C", source="ref").Critic(STATE_DIM).nn
    critic.optimizer = tf.keras.optimizers.Adam(.01)
    with pytest.raises(NotImplementedError, match=r"Problem 3 \(v\)"):
        critic.train_step(*_transitions(8, 2))
    # and `python A2C.py` says so instead of a traceback
    with pytest.raises(SystemExit, match=r"Problem 3 \(v\)"):
        stub.main(["--episodes", "1", "--render", "none"])
