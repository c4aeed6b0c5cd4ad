"""Problem 3 (v), grader-only: the Critic's TD error and its semi-gradient update, checked
against computations made here from the critic's own network (they reveal the solution,
so this file is not shipped), and the starter kit's stubbed Critic.

The Critic runs in the worker of part 3.v on transitions drawn here from a hidden seed;
probes_p3_grading.py returns what its network and train_step return, its weights and its
layers; V(s), the TD error and the gradients they must give are computed here (dense_numpy),
so none of them is the worker's word. A network of layers dense_numpy does not know is
checked with the worker's own values and derivatives instead, and a note says so."""
import importlib.util

import numpy as np
import pytest

from grader import kit, run
from grader.kit import load
from problem_3 import bars_p3, dense_numpy, probes_p3, probes_p3_grading

STATE_DIM = 4
GAMMA = .6  # the handout's discount (A2C.py's given GAMMA)


def _transitions(n, seed):
    rng = kit.hidden_rng(f"transitions-{seed}") if isinstance(seed, str) else np.random.default_rng(seed)
    state = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    state_next = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    reward = rng.choice([1., -10.], p=[.8, .2], size=(n, 1)).astype(np.float32)
    return state, reward, state_next


def _values(values, n):
    return np.asarray(values, np.float64).reshape(n, 1)


def _flat(arrays):
    return np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays])


def _fallback(layers):
    run.note("3.v-fallback", "Problem 3 (v): the Critic's network has "
             f"{dense_numpy.why_unsupported(layers)}, which the grader does not evaluate itself: "
             "its TD error and update were checked against the network's values as the worker computed them")


def _own_values(layers, reported, x, n):
    """V(x) as computed here from the network's layers, checked against what self.nn returned."""
    value = _values(dense_numpy.forward(layers, x)[0], n)
    worst = float(np.abs(value - reported).max())
    assert worst <= 1e-4 * (1 + np.abs(value).max()), \
        f"self.nn(s) differs from what its own layers compute by up to {worst:.3g}"
    return value


@pytest.mark.part("3.v", points=2)
def test_td_error_is_reward_plus_discounted_next_value_minus_value():
    with kit.explain("Problem 3 (v): train_step must return the TD error of Eq. (14), "
                     "r + GAMMA * V(s') - V(s), from the value network before its update, one per "
                     "transition (batch_size x 1)."):
        w = kit.worker("3.v")
        state, reward, state_next = _transitions(50, "td")
        # make V vary strongly with the state (every weight drawn from N(0, 0.5)), so each term
        # of the TD error is visible
        weight_seed = kit.hidden_seed("critic-weights") % 2 ** 32
        v, v_next, layers = w.call(probes_p3_grading.critic_with_drawn_weights, 0, weight_seed, .5,
                                   state, state_next)
        v, v_next = _values(v, 50), _values(v_next, 50)
        if dense_numpy.supported(layers):
            v, v_next = _own_values(layers, v, state, 50), _own_values(layers, v_next, state_next, 50)
        else:
            _fallback(layers)
        assert np.std(v) > .3 and np.std(v_next) > .3, "the test needs V(s) that varies with s"
        expected = reward + GAMMA * v_next - v   # Eq. (14), with the network before the step
        td_error = np.asarray(w.call(probes_p3.train_step, state, reward, state_next))
        assert td_error.shape == (50, 1), \
            f"train_step on 50 transitions returned shape {td_error.shape}, expected (50, 1)"
        err = np.abs(td_error - expected)
        worst = int(err.argmax())
        tol = bars_p3.TD_ERROR_TOL
        assert err.max() <= tol + tol * np.abs(expected).max(), (
            f"transition {worst}: r = {reward[worst, 0]:g}, V(s) = {v[worst, 0]:.4f}, "
            f"V(s') = {v_next[worst, 0]:.4f}: expected TD error {expected[worst, 0]:.4f}, got "
            f"{td_error[worst, 0]:.4f} ({int((err > 1e-3).sum())} of 50 transitions differ)")


def _sum_to(grad, shape):
    """grad (of a broadcast result) summed back to an operand's shape, as backpropagation does."""
    while grad.ndim > len(shape):
        grad = grad.sum(axis=0)
    for axis, n in enumerate(shape):
        if n == 1 and grad.shape[axis] != 1:
            grad = grad.sum(axis=axis, keepdims=True)
    return grad


def _chain(d_out, jacobians, weights):
    """The gradient with respect to the weights, from d loss / d output and d output / d weights
    (one Jacobian per variable, shaped output shape + variable shape; None: no dependence)."""
    return _flat([np.zeros(np.shape(wt)) if jac is None else
                  np.tensordot(d_out, np.asarray(jac, np.float64), axes=d_out.ndim)
                  for jac, wt in zip(jacobians, weights)])


def cos(a, b):
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def _semi_and_full(w, state, reward, state_next):
    """A new critic on plain SGD (kept for sgd_step) and the gradients of the squared TD error
    on the batch: with V(s') held fixed (semi) and through V(s') too (full), computed here."""
    n = len(state)
    net = w.call(probes_p3_grading.critic_on_sgd, 0, 1e-3, state, state_next)
    assert net["had_optimizer"], "the given train_step applies self.optimizer, and the Critic has none"
    weights, layers = net["weights"], net["layers"]
    value = np.asarray(net["value"], np.float64)
    value_next = np.asarray(net["value_next"], np.float64)
    own = dense_numpy.supported(layers)
    if own:
        value = _own_values(layers, value.reshape(n, 1), state, n)
        value_next = _own_values(layers, value_next.reshape(n, 1), state_next, n)
    else:
        _fallback(layers)
    # loss = sum over the broadcast TD errors td of td^2: d loss / d td = 2 td
    d_td = 2 * (reward + GAMMA * value_next - value)

    def gradient(d_out, x, jacobians):
        if own:  # by backpropagation here, through the network's own layers
            grads = dense_numpy.vjp(layers, x, d_out, len(weights))
            return _flat([np.zeros(np.shape(wt)) if g is None else g for g, wt in zip(grads, weights)])
        return _chain(d_out, jacobians, weights)
    semi = gradient(_sum_to(-d_td, value.shape), state, net.get("d_value"))
    full = semi + gradient(_sum_to(GAMMA * d_td, value_next.shape), state_next, net.get("d_value_next"))
    return net, semi, full


@pytest.mark.part("3.v", points=2)
def test_train_step_is_a_semi_gradient_step():
    """With plain SGD in place of Adam, one train_step must move the parameters along
    -grad of sum (r + GAMMA * V(s') - V(s))^2 with V(s') held constant (any positive scale:
    a mean, a sum or half of either), and not along the full gradient through V(s'). The
    gradients are worked out here, by backpropagation through the network's layers."""
    with kit.explain("Problem 3 (v): the Critic's update must be a gradient step on the squared TD "
                     "error (Eq. 16), with V(s') held fixed as part of the label y (Eq. 15)."):
        w = kit.worker("3.v")
        # Hidden transitions: redrawn (a new critic each time) until they tell the two
        # gradients apart, which a draw may not for some networks.
        for attempt in range(5):
            state, reward, state_next = _transitions(64, f"sgd-{attempt}")
            net, semi, full = _semi_and_full(w, state, reward, state_next)
            if cos(semi, full) < .95:
                break
        assert cos(semi, full) < .95, "the test's data must tell the two gradients apart"
        before = _flat(net["weights"])
        step = _flat(w.call(probes_p3_grading.sgd_step, state, reward, state_next)) - before
        assert np.linalg.norm(step) > 0, "train_step did not change the value network's weights"
        assert cos(step, -semi) > bars_p3.SEMI_GRADIENT_COSINE, (
            f"the update is not a gradient step on the squared TD error with V(s') fixed: its "
            f"cosine with that step is {cos(step, -semi):.3f} (1 expected), with the step that also "
            f"differentiates through V(s') {cos(step, -full):.3f}")


def _load_make_starter():
    if not (kit.REPO_ROOT / "grader" / "commands" / "make_starter.py").is_file():
        pytest.skip("the starter cutter is not in this checkout")
    from grader.commands import make_starter
    return make_starter


def test_starter_critic_fails_naming_its_part(tmp_path, tf, monkeypatch):
    """The starter kit's A2C.py: no solution line left, the Actor works, each Critic region
    raises naming part 3 (v), and `python A2C.py` says so."""
    import shutil
    for given in (kit.REPO_ROOT / "Problem_3").glob("*.py"):  # the given files beside it (a2c_utils)
        if given.name != "A2C.py":
            shutil.copy2(given, tmp_path / given.name)
    monkeypatch.syspath_prepend(str(tmp_path))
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
