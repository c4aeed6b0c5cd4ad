"""Probes of Problem 3's self-checks (test_a2c.py): each calls your code for one check (see tests/kit.py).

They build the inputs' stand-ins, call the submission's Critic (part 3.v: the submission's
Critic regions with the given code around them) or its whole A2C.py (3.vi), and return raw
values; every check and expected value is in the test. The helpers that take an `a2c` module
or a critic also serve dev/bench/sweep_a2c_critic.py, which measures critics in its own
process exactly as the tests do.
"""
import numpy as np

import kit

STATE_DIM, ACTION_DIM = 4, 2
_current = {}  # the critic a test built, kept for the test's next calls


def new_critic(a2c, seed=0):
    """A Critic built after seeding, so its initial weights are the same every run."""
    import keras
    keras.utils.set_random_seed(seed)
    return a2c.Critic(STATE_DIM)


def keep(critic):
    _current["critic"] = critic
    return critic


def start_critic(seed, state):
    """A new Critic (kept for train_step below) and what its self.nn returns on `state`."""
    critic = keep(new_critic(kit.module("A2C"), seed))
    return critic.nn(state)


def values_around_a_step(seed, state, reward, state_next):
    """A new Critic (kept): self.nn on `state` before and after one train_step, and the TD
    errors that step returned."""
    critic = keep(new_critic(kit.module("A2C"), seed))
    before = _plain_array(critic.nn(state))
    td_error = critic.train_step(state, reward, state_next)
    return {"before": before, "td_error": td_error, "after": _plain_array(critic.nn(state))}


def _plain_array(value):
    return np.array(value.numpy() if hasattr(value, "numpy") else value)


def train_step(state, reward, state_next):
    """What one train_step of the kept critic returns."""
    return _current["critic"].train_step(state, reward, state_next)


def train_repeatedly(critic, state, reward, state_next, steps):
    """What train_step returns, `steps` times on one batch."""
    return [critic.train_step(state, reward, state_next) for _ in range(steps)]


def fixed_batch_td_errors(seed, state, reward, state_next, steps):
    """A new Critic trained `steps` times on one batch: the TD errors of every step."""
    critic = new_critic(kit.module("A2C"), seed)
    return train_repeatedly(critic, state, reward, state_next, steps)


def train_on_constant_reward(critic, state, reward, steps):
    """Trains with s' = s `steps` times; returns V(s) (self.nn) afterwards."""
    for _ in range(steps):
        critic.train_step(state, reward, state)
    return critic.nn(state)


def kept_constant_reward_values(state, reward, steps):
    """The kept critic (start_critic) trained on a constant reward: V(s) afterwards."""
    return train_on_constant_reward(_current["critic"], state, reward, steps)


def linear_value_step(seed, state, reward, state_next, kernel, lr):
    """A new Critic whose value network is replaced by V(s) = s @ kernel (no bias) and whose
    optimizer by plain SGD(lr), so that one train_step moves the kernel by -lr times the
    gradient it followed: its TD errors and the kernel after the step."""
    import keras

    critic = new_critic(kit.module("A2C"), seed)
    layer = keras.layers.Dense(1, use_bias=False)
    critic.nn = keras.Sequential([keras.Input((STATE_DIM,)), layer])
    layer.set_weights([kernel])
    critic.optimizer = keras.optimizers.SGD(learning_rate=lr)
    td_error = critic.train_step(state, reward, state_next)
    return {"td_error": td_error, "kernel": layer.get_weights()[0]}


# ---- 3.vi: short training runs of the given loop and Actor with the submitted Critic ---------

# The short runs' length: every critic of dev/bench/sweep_a2c_critic.py beats a random policy
# by its margin within it (docs/thresholds.md).
SHORT_RUN_STEPS = 2000


class StepBudget:
    """Wraps an environment and counts down the steps left of a training budget."""

    def __init__(self, env, steps):
        self.env, self.left = env, steps
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def reset(self, **kwargs):
        return self.env.reset(**kwargs)

    def step(self, action):
        self.left -= 1
        return self.env.step(action)


class RandomActor:
    def get_action(self, state):
        return int(np.random.randint(ACTION_DIM))


def train_short(a2c, seed, make_critic=None):
    """One short seeded run of a2c's training loop and Actor (SHORT_RUN_STEPS steps, batches of
    256) with a2c's Critic (or make_critic()); returns the trained Actor."""
    import keras
    keras.utils.set_random_seed(seed)
    actor = a2c.Actor(STATE_DIM, ACTION_DIM)
    env = StepBudget(a2c.make_env(), SHORT_RUN_STEPS)
    buffer = a2c.ReplayBuffer(10 * 256, STATE_DIM)
    critic = make_critic() if make_critic else a2c.Critic(STATE_DIM)
    episode = 0
    while env.left > 0:  # one episode at a time, on one replay buffer
        a2c.train(env, actor, critic, 1, batch_size=256, replay_buffer=buffer,
                  seed=seed if episode == 0 else None)
        episode += 1
    return actor


def short_run_rewards(a2c, seed, make_critic=None):
    """train_short, then the test rewards of the trained policy and of a random one (20
    episodes each, the same initial states), in this process (dev/bench/sweep_a2c_critic.py)."""
    actor = train_short(a2c, seed, make_critic)
    trained = a2c.run_actor(a2c.make_env(), actor, 20, render=False, seed=100)
    baseline = a2c.run_actor(a2c.make_env(), RandomActor(), 20, render=False, seed=100)
    return trained, baseline


def _weights(critic):
    nn = getattr(critic, "nn", None)
    return [np.array(w, np.float64) for w in nn.get_weights()] if hasattr(nn, "get_weights") else []


def short_run(seed):
    """train_short with the submission's Critic in the given A2C.py (part 3.vi; the grader runs
    the repository's file with the submission's Critic regions): the trained Actor's network as
    plain values (the test runs its test episodes itself), how many times the Critic's
    train_step was called, and how far its value network's weights moved."""
    from problem_3.dense_numpy import describe
    a2c = kit.module("A2C")
    made = []

    def make_critic():
        critic = a2c.Critic(STATE_DIM)
        step, calls = critic.train_step, []

        def counted(*args, **kwargs):
            calls.append(1)
            return step(*args, **kwargs)
        critic.train_step = counted
        made.append((critic, _weights(critic), calls))
        return critic
    actor = train_short(a2c, seed, make_critic)
    critic, start, calls = made[0]
    end = _weights(critic)
    moved = max((float(np.abs(a - b).max()) for a, b in zip(start, end) if a.shape == b.shape and a.size),
                default=0.)
    return {"actor": describe(actor.nn), "critic_steps": len(calls), "critic_moved": moved,
            "critic_weights": len(end)}
