"""Problem 3: an actor-critic agent for Gymnasium's CartPole-v0, in TensorFlow 2.

    python A2C.py                          # train 90 episodes, plot, run 3 test episodes, export
    python A2C.py --episodes 60 --seed 5   # shorter run, another seed
    python A2C.py --render gif             # test episodes as ../plots/p3_test_episodes.gif

The actor (given) is a softmax policy pi(a|s); the critic (Problem 3 (v)) learns the
reward-to-go V(s) from the TD error r + GAMMA * V(s') - V(s), which also scales the actor's
policy-gradient step. Outputs: the reward history plot, the test episodes (a window, else a
GIF) and frozen_actor.pb, in paths relative to this file's folder. Ctrl+C stops training
early; the plot, the test episodes and the export still happen. See a2c_utils.py.
"""
import argparse
import os
import sys

import a2c_utils  # first: it loads TensorFlow without its start-up notices
import matplotlib.pyplot as plt  # noqa: F401  (after a2c_utils: it picks the back end)
import numpy as np
import tensorflow as tf
from a2c_utils import (ENV_ID, RENDER_CHOICES, ReplayBuffer, episode_line, gif_writer,  # noqa: F401
                       half_size, has_display, make_env, plot_reward_history, positive_int, shown)

# maximum number of training episodes
NUM_EPISODES = 90
# maximum number of steps per episode (CartPole-v0 truncates episodes at 200 steps)
MAX_EP_STEPS = 200
# reward discount factor
GAMMA = .6
# once NUM_EPISODES or ctrl-c is reached, number of test episodes to run
NUM_TEST_EPISODES = 3
# batch size used for the training
BATCH_SIZE = 1000
# maximum number of transitions stored in the replay buffer
MAX_REPLAY_BUFFER_SIZE = BATCH_SIZE * 10
# reward that is returned when the episode terminates early (i.e. the controller fails)
FAILURE_REWARD = -10.
# path where to save the actor after training
FROZEN_ACTOR_PATH = 'frozen_actor.pb'
# where the test episodes go when there is no display
TEST_GIF_PATH = '../plots/p3_test_episodes.gif'
REWARD_PLOT_PATH = '../plots/p3_reward_history.png'

# the folder of this file: the output paths above are relative to it, as when run from it
HERE = os.path.dirname(os.path.abspath(__file__))


def script_path(path):
    """path relative to this file's folder (an absolute path stays as it is)."""
    return os.path.join(HERE, path)


# setting the random seed makes things reproducible (train_actor_critic seeds Python,
# NumPy and TensorFlow with it)
random_seed = 2


class Actor:
    def __init__(self, state_dim, action_dim):
        """
        An actor for Actor-Critic reinforcement learning. This actor represents
        a stochastic policy. It predicts a distribution over actions conditioned
        on a given state. The distribution can then be sampled to produce
        a single control action.

        arguments:
            state_dim: an integer, number of states of the system
            action_dim: an integer, number of possible actions of the system
        """
        self.state_dim = state_dim
        self.action_dim = action_dim

        # the neural network (input will be state, output is unscaled probability distribution)
        # note: the neural network must be entirely linear to support verification
        # (named 'sequential' so that the frozen graph holds 'sequential/actor_outputs/BiasAdd',
        # the node the next homework's verification reads)
        self.nn = tf.keras.Sequential([
            tf.keras.Input(shape=(state_dim,), name='actor_state_input'),
            tf.keras.layers.Dense(128, activation='relu',
                                  kernel_initializer=tf.keras.initializers.RandomNormal(0., .1),
                                  bias_initializer=tf.keras.initializers.Constant(.1),
                                  name='actor_h1'),
            tf.keras.layers.Dense(action_dim, activation=None,
                                  kernel_initializer=tf.keras.initializers.RandomNormal(0., .1),
                                  bias_initializer=tf.keras.initializers.Constant(.1),
                                  name='actor_outputs'),
        ], name='sequential')
        # epsilon 1e-8, that of the handout's tf.train.AdamOptimizer: Keras' default 1e-7 damps
        # the steps of weights with small gradients, so the updates would differ from the handout's
        self.optimizer = tf.keras.optimizers.Adam(.01, epsilon=1e-8)
        # the policy pi(.|s) as one concrete graph function: get_action calls it at every
        # environment step, and a concrete function skips tf.function's per-call checks
        self._action_probs = tf.function(lambda state: tf.math.softmax(self.nn(state))) \
            .get_concrete_function(tf.TensorSpec([None, state_dim], tf.float32))

    def loss(self, state, action, td_error):
        """The policy-gradient loss -mean(log pi(a|s) * td_error) and its terms (Eq. 11, 13).

        returns: (loss, expected_v) where expected_v = log pi(a|s) * td_error (batch_size X 1)
        """
        # probability distribution over potential actions
        action_probs = tf.math.softmax(self.nn(state))
        # convert action label to one_hot format
        action_one_hot = tf.one_hot(action[:, 0], self.action_dim, dtype=tf.float32)
        # log of the action probability, clipped for numerical stability
        log_action_prob = tf.reduce_sum(
            tf.math.log(tf.clip_by_value(action_probs, 1e-14, 1.)) * action_one_hot,
            axis=1, keepdims=True)
        # the expected reward to go for this sample (J(theta)) (Eqn. 11)
        expected_v = log_action_prob * td_error
        # taking the negative so that we effectively maximize
        return -tf.reduce_mean(expected_v), expected_v

    @tf.function(reduce_retracing=True)
    def _train_step(self, state, action, td_error):
        with tf.GradientTape() as actor_tape:
            loss, expected_v = self.loss(state, action, td_error)
        variables = self.nn.trainable_variables
        self.optimizer.apply_gradients(zip(actor_tape.gradient(loss, variables), variables))
        return expected_v

    def train_step(self, state, action, td_error):
        """
        Runs the training step

        arguments:
            state: a batch of states (batch_size X state_dim)
            action: a batch of integers (batch_size X 1), the actions taken (0 indexed)
            td_error: a batch of floats (batch_size X 1), the temporal differences
        returns:
            expected_v: the expected reward for each of the samples in the batch,
            as a numpy array (batch_size X 1)
        """
        return self._train_step(tf.convert_to_tensor(state, tf.float32),
                                tf.convert_to_tensor(action, tf.int32),
                                tf.convert_to_tensor(td_error, tf.float32)).numpy()

    def action_probs(self, state):
        """The policy pi(.|s) for a batch of states (batch_size X state_dim), as numpy."""
        return self._action_probs(tf.convert_to_tensor(state, tf.float32)).numpy()

    def get_action(self, state):
        """
        Get an action for a given state by predicting a probability distribution
        over actions and sampling one.

        arguments:
            state: an array of size (state_dim) representing the current state
        returns:
            action: an integer (0 indexed) corresponding to the action taken by the actor
        """
        action_probs = self.action_probs(np.asarray(state, np.float32)[np.newaxis, :])[0]
        # float64 so that the probabilities pass NumPy's sums-to-one check
        action_probs = action_probs.astype(np.float64)
        return int(np.random.choice(self.action_dim, p=action_probs / action_probs.sum()))

    def export(self, frozen_actor_path):
        """
        Exports the neural network underlying the actor and its weights as a frozen
        TensorFlow graph (a GraphDef whose variables are constants): feed a float32 batch
        of states to 'actor_state_input:0', read the unscaled action scores (logits)
        from 'actor_outputs:0' (the same tensor as 'sequential/actor_outputs/BiasAdd:0', the
        name the next homework's verification reads).

        arguments:
            frozen_actor_path: a string, the path where to save the actor network
        """
        a2c_utils.export_frozen(self.nn, self.state_dim, frozen_actor_path)


class Critic:
    def __init__(self, state_dim):
        """
        A critic for Actor-Critic reinforcement learning. This critic works
        by estimating a value function (expected reward-to-go) for given
        states. It is trained using Temporal Difference error learning (TD error).

        arguments:
            state_dim: an integer, number of states of the system
        """
        self.state_dim = state_dim

        ######### Your code starts here #########
        # Problem 3 (v): build self.nn, the value network: a Keras model that maps a batch of
        # states (batch_size X state_dim) to the estimated reward-to-go V(s) (batch_size X 1).
        # Hint: look at the implementation of the actor. A neural network architecture like
        # the actor's, with a single output, should do the trick, but feel free to experiment!
        # Hint: the given train_step trains exactly the variables of self.nn.
        critic_hidden = tf.keras.layers.Dense(
            128, activation="relu", name="critic_h1",
            kernel_initializer=tf.keras.initializers.RandomNormal(stddev=.1),
            bias_initializer=tf.keras.initializers.Constant(.1))
        critic_value = tf.keras.layers.Dense(
            1, name="critic_value",
            kernel_initializer=tf.keras.initializers.RandomNormal(stddev=.1),
            bias_initializer=tf.keras.initializers.Constant(.1))
        self.nn = tf.keras.Sequential(
            [tf.keras.Input(shape=(state_dim,)), critic_hidden, critic_value], name="critic")
        ######### Your code ends here #########

        # the optimizer of the given train_step (epsilon 1e-8 as the handout's, see Actor)
        self.optimizer = tf.keras.optimizers.Adam(.01, epsilon=1e-8)

    def td_error_and_loss(self, state, reward, state_next):
        """
        The TD errors of a batch of transitions and the loss that trains the critic.

        arguments (float32 tensors):
            state: a batch of initial states (batch_size X state_dim)
            reward: a batch of rewards (batch_size X 1)
            state_next: a batch of 'future states' (batch_size X state_dim)
        returns:
            td_error: the TD error of each transition (batch_size X 1)
            loss: the loss to minimize (a scalar)
        """
        ######### Your code starts here #########
        # Problem 3 (v): compute td_error, the TD error of Eq. (14), and loss, the squared TD
        # error of Eq. (16) averaged over the batch.
        # Hint: V(s') serves as a 'label' (Eq. 15), even though it is produced by the neural
        # network as well: no gradient may flow through it (see tf.stop_gradient).
        # Hint: keep every tensor batch_size X 1; mixing (batch_size,) with (batch_size, 1)
        # broadcasts silently to batch_size X batch_size.
        value_next = tf.stop_gradient(self.nn(state_next))
        value = self.nn(state)
        td_error = reward + GAMMA * value_next - value
        loss = tf.reduce_mean(tf.square(td_error))
        ######### Your code ends here #########
        return td_error, loss

    @tf.function(reduce_retracing=True)
    def _train_step(self, state, reward, state_next):
        with tf.GradientTape() as critic_tape:
            td_error, loss = self.td_error_and_loss(state, reward, state_next)
        variables = self.nn.trainable_variables
        self.optimizer.apply_gradients(zip(critic_tape.gradient(loss, variables), variables))
        return td_error

    def train_step(self, state, reward, state_next):
        """
        Runs the training step

        arguments:
            state: a batch of initial states (batch_size X state_dim)
            reward: a batch of rewards (batch_size X 1)
            state_next: a batch of 'future states' (batch_size X state_dim)
            each sample (state, reward, state_next) corresponds to a given transition
        returns:
            td_error: the td errors of the batch, as a numpy array (batch_size X 1)
        """
        return self._train_step(tf.convert_to_tensor(state, tf.float32),
                                tf.convert_to_tensor(reward, tf.float32),
                                tf.convert_to_tensor(state_next, tf.float32)).numpy()


def run_actor(env, actor, num_episodes, render=True, frames=None, seed=None):
    """
    Runs the actor on the environment for num_episodes and prints each episode's reward

    arguments:
        env: the gymnasium environment (made with the render_mode to use)
        actor: an instance of the Actor class
        num_episodes: number of episodes to run the actor for
        render: whether to collect the frames of an 'rgb_array' environment (a 'human'
            one draws its window by itself)
        frames: a list that the rendered frames are appended to (every other frame, at
            half size, to keep the GIF small)
        seed: seeds the environment's first reset
    returns:
        the list of episode rewards
    """
    collect = render and frames is not None and env.render_mode == "rgb_array"
    print("Test episodes (reward +1 per step, no failure penalty):")
    rewards = []
    for i_episode in range(num_episodes):
        state, _ = env.reset(seed=seed if i_episode == 0 else None)
        total_reward, terminated = 0., False
        for t in range(MAX_EP_STEPS):
            if collect and t % 2 == 0:
                frames.append(half_size(env.render()))
            action = actor.get_action(state)
            state, reward, terminated, truncated, _ = env.step(action)
            total_reward += reward
            if terminated or truncated:
                break
        print(episode_line("Test", i_episode, num_episodes, total_reward, t + 1, terminated),
              flush=True)
        rewards.append(total_reward)
    return rewards


def train(env, actor, critic, num_episodes=NUM_EPISODES, batch_size=BATCH_SIZE,
          buffer_size=MAX_REPLAY_BUFFER_SIZE, replay_buffer=None, seed=None):
    """
    The actor-critic training loop. Ctrl+C stops it early.

    arguments:
        env: the gymnasium environment
        actor, critic: an Actor and a Critic (anything with their train_step)
        num_episodes: number of episodes to train for
        batch_size: transitions per training step; training starts once the replay
            buffer holds that many
        buffer_size: how many of the latest transitions the replay buffer keeps
        replay_buffer: the ReplayBuffer to fill (default: a new one of buffer_size)
        seed: seeds the environment's first reset
    returns:
        the reward of each finished episode, as a numpy array
    """
    state_dim = env.observation_space.shape[0]
    if replay_buffer is None:
        replay_buffer = ReplayBuffer(buffer_size, state_dim)
    reward_history, trained = [], False
    try:
        print(f"Training episodes (reward +1 per step; a failed episode's last step counts "
              f"FAILURE_REWARD = {FAILURE_REWARD:g} instead):")
        for i_episode in range(num_episodes):
            # reset the environment to a random initial state for each episode
            state, _ = env.reset(seed=seed if i_episode == 0 else None)
            episode_reward = 0.
            for t in range(MAX_EP_STEPS):
                # uses the actor to get an action at the current state
                action = actor.get_action(state)
                # the next state and reward, given we take action at the current state
                state_next, reward, terminated, truncated, _ = env.step(action)
                # terminated: the pole fell or the cart left the track (a failure);
                # truncated: the 200-step limit was reached (a success, no penalty)
                if terminated:
                    reward = FAILURE_REWARD
                # accumulate the reward for this whole episode
                episode_reward += reward
                # store the observed transition in our replay buffer for training
                replay_buffer.add(state, action, reward, state_next)

                # once the replay buffer holds enough samples, we train the critic then the actor
                if len(replay_buffer) >= batch_size:
                    if not trained:  # said once, so a short run shows where training began
                        print(f"The replay buffer holds {batch_size} transitions: training starts "
                              f"(episode {i_episode + 1})")
                        trained = True
                    # we sample batch_size transitions from our replay buffer
                    states, actions, rewards, states_next = replay_buffer.sample(batch_size)
                    # compute the TD error using the critic (and train it)
                    td_error = critic.train_step(states, rewards, states_next)
                    # train the actor (we don't need the expected value unless you want to log it)
                    actor.train_step(states, actions, td_error)

                # update current state for next iteration
                state = state_next
                if terminated or truncated:
                    break
            reward_history.append(episode_reward)
            # print how well we did on this episode
            print(episode_line("Training", i_episode, num_episodes, episode_reward, t + 1, terminated),
                  flush=True)
    except KeyboardInterrupt:
        print(f"training interrupted after {len(reward_history)} episodes")
    if not trained:
        print(f"Not trained: training starts once the replay buffer holds {batch_size} "
              f"transitions, and these episodes stored {len(replay_buffer)}. Run more episodes "
              f"(the default {NUM_EPISODES} trains).")
    return np.array(reward_history)


def resolve_render(render):
    """The render mode to use ('window', 'gif' or 'none'): 'auto' picks a window where there is
    a display, else a GIF; a mode that cannot work stops here, before any training."""
    return a2c_utils.choose_render(render, has_display(), gif_writer() is not None)


def run_test_episodes(actor, env_id, render, seed):
    """Runs the test episodes, rendered as `render` says; a rendering failure only warns."""
    a2c_utils.play_test_episodes(run_actor, actor, env_id, render, seed, NUM_TEST_EPISODES,
                                 script_path(TEST_GIF_PATH))


def train_actor_critic(num_episodes=NUM_EPISODES, seed=random_seed, render="auto", env_id=ENV_ID):
    render = resolve_render(render)
    # setup the gymnasium environment
    env = make_env(env_id)
    state_dim = env.observation_space.shape[0]
    action_dim = env.action_space.n

    # seeds Python, NumPy and TensorFlow: the networks' initial weights and every sample
    tf.keras.utils.set_random_seed(seed)
    # create an actor and a critic network
    actor = Actor(state_dim, action_dim)
    critic = Critic(state_dim)

    # you can stop the training at any time using ctrl+c (the actor will
    # still be tested and its network exported for verification)
    reward_history = train(env, actor, critic, num_episodes, seed=seed)
    env.close()

    # plot reward history, run the test episodes, export the actor network and its weights
    # (for the verification in the next homework)
    try:
        plot_reward_history(reward_history, script_path(REWARD_PLOT_PATH))
        run_test_episodes(actor, env_id, render, seed=seed + 1)
    finally:
        actor.export(script_path(FROZEN_ACTOR_PATH))
        print(f"Actor exported to {shown(script_path(FROZEN_ACTOR_PATH))}")
    return reward_history


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description="Train an actor-critic agent on CartPole.")
    parser.add_argument("--episodes", type=positive_int, default=NUM_EPISODES,
                        help="number of training episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=random_seed,
                        help="random seed (default: %(default)s)")
    parser.add_argument("--render", choices=RENDER_CHOICES, default="auto",
                        help="how to show the test episodes: a window, ../plots/p3_test_episodes.gif, "
                             "or not at all; auto = window if there is a display, else gif")
    parser.add_argument("--env", default=ENV_ID, help="gymnasium environment id (default: %(default)s)")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    try:
        train_actor_critic(args.episodes, args.seed, args.render, args.env)
    except NotImplementedError as exc:  # the starter kit: say which part is still to do
        sys.exit(f"A2C.py: {exc}")


if __name__ == "__main__":
    main()
