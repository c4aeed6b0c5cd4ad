"""The original Problem 3 A2C.py (TensorFlow 1 graph code), for the side-by-side benchmark.

    python dev/bench/bench_a2c_original.py [--seed 2] [--episodes 90]

Written from the handout as the original starter was, with the handout's Critic
filled in: a TF1 graph (placeholders, sess.run, tf.train.AdamOptimizer, whose epsilon is
1e-8) on tf.compat.v1, the Keras 2 layers from the tf-keras package
(TF_USE_LEGACY_KERAS=1), the replay buffer grown with np.vstack at every step and trimmed
at each episode start, the global NumPy generator for actions and batches, and
`random_seed` seeding NumPy and TensorFlow's graph (np.random.seed / tf.set_random_seed).
The old gym API (env.seed, reset() -> state, step() -> (state, reward, done, info)) comes
from a thin shim over Gymnasium's CartPole-v0. Left out: rendering, the reward plot and the
frozen-graph export (they do not touch training).

Prints each episode's reward as the original did, then one JSON line
{"history": [...], "tests": [...], "seconds": ...} for dev/bench/bench_a2c.py --side-by-side.
--lockstep FILE.npz instead saves the initial weights of a fresh actor and critic, a fixed
batch, and the TD errors and weights after 20 critic-then-actor updates on it, for
dev/bench/bench_a2c.py --lockstep to repeat with the kit's classes.

Needs tf-keras (benchmark only): pip install --no-deps -r dev/bench/requirements-bench.txt
"""
import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")  # TF 2.21 prints its oneDNN notice regardless of the log level
os.environ["TF_USE_LEGACY_KERAS"] = "1"  # tf.keras = tf-keras (Keras 2), as TensorFlow 1 had it

import gymnasium
import numpy as np

try:
    import tf_keras  # noqa: F401  (only to fail early with a clear message)
except ImportError:
    sys.exit("bench_a2c_original.py needs tf-keras: "
             "pip install --no-deps -r dev/bench/requirements-bench.txt")
import tensorflow.compat.v1 as tf

tf.disable_v2_behavior()
tf.logging.set_verbosity(tf.logging.ERROR)

# maximum number of training episodes
NUM_EPISODES = 90
# maximum number of steps per episode
# CartPole-V0 has a maximum of 200 steps per episodes
MAX_EP_STEPS = 200
# reward discount factor
GAMMA = .6
# once MAX_EPISODES or ctrl-c is pressed, number of test episodes to run
NUM_TEST_EPISODES = 3
# batch size used for the training
BATCH_SIZE = 1000
# maximum number of transitions stored in the replay buffer
MAX_REPLAY_BUFFER_SIZE = BATCH_SIZE * 10
# reward that is returned when the episode terminates early (i.e. the controller fails)
FAILURE_REWARD = -10.

# setting the random seed makes things reproducible (set in main: the benchmark varies it)
random_seed = 2


class OldGymCartPole:
    """gym's old API over Gymnasium: env.seed(s) seeds the next reset, reset() returns the
    state, step() returns (state, reward, done, info) with done = terminated or truncated."""

    def __init__(self, env_id="CartPole-v0"):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date")
            self.env = gymnasium.make(env_id)
        self.observation_space, self.action_space = self.env.observation_space, self.env.action_space
        self._seed = None

    def seed(self, seed):
        self._seed = seed

    def reset(self):
        state, _ = self.env.reset(seed=self._seed)
        self._seed = None
        return state

    def step(self, action):
        state, reward, terminated, truncated, info = self.env.step(action)
        return state, reward, terminated or truncated, info


class Actor:
    def __init__(self, sess, state_dim, action_dim):
        self.sess = sess
        self.state_dim = state_dim
        self.action_dim = action_dim

        # the inputs of the actor's graph
        self.state_input = tf.placeholder(tf.float32, [None, self.state_dim], name='actor_state_input')
        self.action_input = tf.placeholder(tf.int32, [None, 1], name='actor_action_input')
        self.td_error_input = tf.placeholder(tf.float32, [None, 1], name='actor_td_error_input')

        # the neural network (input will be state, output is unscaled probability distribution)
        # note: the neural network must be entirely linear to support verification
        self.nn = tf.keras.Sequential([
            tf.keras.layers.Dense(128, activation='relu', input_shape=(state_dim,),
                                  kernel_initializer=tf.random_normal_initializer(0., .1),
                                  bias_initializer=tf.constant_initializer(.1)),
            tf.keras.layers.Dense(action_dim, activation=None,
                                  kernel_initializer=tf.random_normal_initializer(0., .1),
                                  bias_initializer=tf.constant_initializer(.1),
                                  name='actor_outputs')])

        # probability distribution over potential actions
        self.action_probs = tf.nn.softmax(self.nn(self.state_input))
        # convert action label to one_hot format
        self.action_one_hot = tf.one_hot(self.action_input[:, 0], self.action_dim)
        # log of the action probability, cliped for numerical stability
        self.log_action_prob = tf.reduce_sum(
            tf.log(tf.clip_by_value(self.action_probs, 1e-14, 1.)) * self.action_one_hot,
            axis=1, keepdims=True)
        # the expected reward to go for this sample (J(theta))
        self.expected_v = self.log_action_prob * self.td_error_input
        # taking the negative so that we effectively maximize
        self.loss = -tf.reduce_mean(self.expected_v)
        # the training step
        self.train_op = tf.train.AdamOptimizer(.01).minimize(self.loss)

    def train_step(self, state, action, td_error):
        expected_v, _ = self.sess.run([self.expected_v, self.train_op], feed_dict={
            self.state_input: state, self.action_input: action, self.td_error_input: td_error})
        return expected_v

    def get_action(self, state):
        action_probs = self.sess.run(self.action_probs,
                                     feed_dict={self.state_input: state[np.newaxis, :]})
        return np.random.choice(np.arange(action_probs.shape[1]), p=action_probs.ravel())


class Critic:
    def __init__(self, sess, state_dim):
        self.sess = sess
        self.state_dim = state_dim

        ######### Your code starts here #########
        # the handout's critic: the actor's network with one output, the TD error with V(s')
        # as a fixed label, the mean squared TD error, Adam(0.01)
        self.state_input = tf.placeholder(tf.float32, [None, state_dim], name='critic_state_input')
        self.reward_input = tf.placeholder(tf.float32, [None, 1], name='critic_reward_input')
        self.state_next_input = tf.placeholder(tf.float32, [None, state_dim],
                                               name='critic_state_next_input')
        self.nn = tf.keras.Sequential([
            tf.keras.layers.Dense(128, activation='relu', input_shape=(state_dim,),
                                  kernel_initializer=tf.random_normal_initializer(0., .1),
                                  bias_initializer=tf.constant_initializer(.1)),
            tf.keras.layers.Dense(1, activation=None,
                                  kernel_initializer=tf.random_normal_initializer(0., .1),
                                  bias_initializer=tf.constant_initializer(.1))])
        self.value = self.nn(self.state_input)
        self.value_next = tf.stop_gradient(self.nn(self.state_next_input))
        self.td_error = self.reward_input + GAMMA * self.value_next - self.value
        self.loss = tf.reduce_mean(tf.square(self.td_error))
        self.train_op = tf.train.AdamOptimizer(.01).minimize(self.loss)
        ######### Your code ends here #########

    def train_step(self, state, reward, state_next):
        ######### Your code starts here #########
        td_error, _ = self.sess.run([self.td_error, self.train_op], feed_dict={
            self.state_input: state, self.reward_input: reward, self.state_next_input: state_next})
        ######### Your code ends here #########
        return td_error


def run_actor(env, actor, num_episodes, render=False):
    rewards = []
    for i_episode in range(num_episodes):
        state = env.reset()
        total_reward = 0.
        for t in range(MAX_EP_STEPS):
            action = actor.get_action(state)
            state, reward, done, info = env.step(action)
            total_reward += reward
            if done:
                print("Reward: ", str(total_reward))
                break
        rewards.append(total_reward)
    return rewards


def train_actor_critic(sess, num_episodes=NUM_EPISODES):
    # setup the OpenAI gym environment
    env = OldGymCartPole('CartPole-v0')
    env.seed(random_seed)
    state_dim = env.observation_space.shape[0]
    action_dim = env.action_space.n

    # create an actor and a critic network and initialize their variables
    actor = Actor(sess, state_dim, action_dim)
    critic = Critic(sess, state_dim)
    sess.run(tf.global_variables_initializer())

    # the replay buffer will store observed transitions
    replay_buffer = np.zeros((0, 2 * state_dim + 2))

    # allocate memory to keep track of episode rewards
    reward_history = np.zeros(num_episodes)

    for i_episode in range(num_episodes):
        # very inefficient way of making sure the buffer isn't too full
        if replay_buffer.shape[0] > MAX_REPLAY_BUFFER_SIZE:
            replay_buffer = replay_buffer[-MAX_REPLAY_BUFFER_SIZE:, :]

        # reset the OpenAI gym environment to a random initial state for each episode
        state = env.reset()
        episode_reward = 0.

        for t in range(MAX_EP_STEPS):
            # uses the actor to get an action at the current state
            action = actor.get_action(state)
            # call gym to get the next state and reward, given we are taking action at the current state
            state_next, reward, done, info = env.step(action)
            # done=True means either the cartpole failed OR we've reached the maximum number of episode steps
            if done and t < (MAX_EP_STEPS - 1):
                reward = FAILURE_REWARD
            # accumulate the reward for this whole episode
            episode_reward += reward
            # store the observed transition in our replay buffer for training
            replay_buffer = np.vstack((replay_buffer, np.hstack((state, action, reward, state_next))))

            # if our replay buffer has accumulated enough samples, we start learning the actor and the critic
            if replay_buffer.shape[0] >= BATCH_SIZE:
                # we sample BATCH_SIZE transition from our replay buffer
                samples_i = np.random.choice(replay_buffer.shape[0], BATCH_SIZE, replace=False)
                state_samples = replay_buffer[samples_i, 0:state_dim]
                action_samples = replay_buffer[samples_i, state_dim:state_dim + 1]
                reward_samples = replay_buffer[samples_i, state_dim + 1:state_dim + 2]
                state_next_samples = replay_buffer[samples_i, state_dim + 2:2 * state_dim + 2]

                # compute the TD error using the critic
                td_error = critic.train_step(state_samples, reward_samples, state_next_samples)

                # train the actor (we don't need the expected value unless you want to log it)
                _ = actor.train_step(state_samples, action_samples, td_error)

            # update current state for next iteration
            state = state_next

            if done:
                break

        # print how well we did on this episode
        print(episode_reward, flush=True)
        reward_history[i_episode] = episode_reward

    # the test episodes, on the same environment as in the original
    tests = run_actor(env, actor, NUM_TEST_EPISODES, render=False)
    return reward_history, tests


def lockstep(path, steps=20):
    """The updates of the original's classes on one fixed batch, saved for the kit to repeat."""
    rng = np.random.default_rng(0)
    state = rng.normal(0, .5, (BATCH_SIZE, 4))
    action = rng.integers(0, 2, (BATCH_SIZE, 1)).astype(float)
    reward = rng.choice([1., FAILURE_REWARD], p=[.9, .1], size=(BATCH_SIZE, 1))
    state_next = state + .05 * rng.normal(size=state.shape)
    with tf.Session() as sess:
        actor, critic = Actor(sess, 4, 2), Critic(sess, 4)
        sess.run(tf.global_variables_initializer())
        start = sess.run(actor.nn.weights + critic.nn.weights)
        td_errors = []
        for _ in range(steps):
            td_errors.append(critic.train_step(state, reward, state_next))
            actor.train_step(state, action, td_errors[-1])
        end = sess.run(actor.nn.weights + critic.nn.weights)
    np.savez(path, state=state, action=action, reward=reward, state_next=state_next,
             td_errors=np.array(td_errors), n_actor=len(actor.nn.weights),
             **{f"start{i}": w for i, w in enumerate(start)}, **{f"end{i}": w for i, w in enumerate(end)})


def main(argv=None):
    global random_seed
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=random_seed)
    parser.add_argument("--episodes", type=int, default=NUM_EPISODES)
    parser.add_argument("--lockstep", metavar="FILE.npz", help="save the fixed-batch updates, no training")
    args = parser.parse_args(argv)
    random_seed = args.seed
    np.random.seed(random_seed)
    tf.set_random_seed(random_seed)
    if args.lockstep:
        return lockstep(args.lockstep)
    start = time.perf_counter()
    with tf.Session() as sess:
        history, tests = train_actor_critic(sess, args.episodes)
    print(json.dumps({"history": history.tolist(), "tests": tests,
                      "seconds": time.perf_counter() - start}))


if __name__ == "__main__":
    main()
