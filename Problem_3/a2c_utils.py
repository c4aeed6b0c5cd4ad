"""What A2C.py needs besides the agent (given code: nothing to fill in here): a quiet TensorFlow,
the environment, the replay buffer, the plot, the test episodes' window or GIF, the export.

Import it before anything that imports TensorFlow: it loads TensorFlow without its start-up
notices, and picks matplotlib's and pygame's off-screen back ends when there is no display.
"""
import os
import sys
import warnings

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before TensorFlow is imported: quiet start-up
# TF 2.21 also prints oneDNN / CPU-feature notices while it loads, whatever the log level
# (TF_ENABLE_ONEDNN_OPTS=0 would hide them, but oneDNN makes convolutions 1.3-1.9x faster
# on x86 CPUs): hide stderr for the import alone; an import error still raises as usual.
_stderr = os.dup(2)
with open(os.devnull, "w") as _null:
    os.dup2(_null.fileno(), 2)
    try:
        import tensorflow as tf
    finally:
        os.dup2(_stderr, 2)
        os.close(_stderr)


def has_display():
    """Whether a window can be opened (an X11 or Wayland session, or macOS / Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


import matplotlib  # noqa: E402

if not has_display():
    matplotlib.use("Agg")  # no screen: the plot is only written to a file
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame draws GIF frames off-screen
import gymnasium as gym  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tensorflow.python.framework.convert_to_constants import convert_variables_to_constants_v2  # noqa: E402

ENV_ID = "CartPole-v0"
RENDER_CHOICES = ("auto", "window", "gif", "none")


def shown(path):
    """path as the user should read it: relative to the working directory."""
    try:
        return os.path.relpath(path)
    except ValueError:  # Windows: on another drive
        return path


def half_size(frame):
    """Halves an H x W x 3 frame by averaging each 2 x 2 block of pixels (area averaging, as
    Pillow's Image.reduce(2)): every other pixel would drop the 1-pixel track line."""
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    blocks = frame[:h, :w].reshape(h // 2, 2, w // 2, 2, -1).astype(np.float32)
    return np.rint(blocks.mean(axis=(1, 3))).astype(np.uint8)


def episode_line(kind, i_episode, num_episodes, reward, steps, failed):
    """One format for training and test episodes: the reward, the steps survived, and
    whether the episode failed (the pole fell or the cart left the track)."""
    return (f"{kind} episode {i_episode + 1:3d}/{num_episodes}: reward {reward:6.1f}, "
            f"{steps:3d} steps{', failed' if failed else ''}")


def positive_int(text):
    """An argparse type: an integer of at least 1."""
    import argparse

    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    return value


def export_frozen(nn, state_dim, frozen_actor_path):
    """Writes the Keras model nn (states -> action scores) as a frozen TensorFlow graph (a
    GraphDef whose variables are constants): input 'actor_state_input:0' (a float32 batch of
    state_dim states), output 'actor_outputs:0'. See Actor.export."""
    logits = tf.function(lambda state: tf.identity(nn(state), name='actor_outputs'))
    concrete = logits.get_concrete_function(
        tf.TensorSpec([None, state_dim], tf.float32, name='actor_state_input'))
    graph_def = convert_variables_to_constants_v2(concrete).graph.as_graph_def()
    directory, name = os.path.split(os.path.abspath(frozen_actor_path))
    tf.io.write_graph(graph_def, directory, name, as_text=False)


class ReplayBuffer:
    """The last `capacity` transitions (s, a, r, s'), in arrays allocated once.

    A ring: the newest transition overwrites the oldest once the buffer is full
    (growing one array with np.vstack at every step would copy all of it each time).
    Batches come from a NumPy Generator (several times faster than np.random.choice
    without replacement) seeded from NumPy's global generator, so seeding NumPy
    makes them reproducible.
    """

    def __init__(self, capacity, state_dim):
        self.capacity = capacity
        self.rng = np.random.default_rng(np.random.randint(2 ** 31 - 1))
        self.states = np.zeros((capacity, state_dim), np.float32)
        self.actions = np.zeros((capacity, 1), np.int32)
        self.rewards = np.zeros((capacity, 1), np.float32)
        self.states_next = np.zeros((capacity, state_dim), np.float32)
        self.size = 0   # number of transitions held
        self.next = 0   # row the next transition goes to

    def __len__(self):
        return self.size

    def add(self, state, action, reward, state_next):
        i = self.next
        self.states[i], self.actions[i, 0] = state, action
        self.rewards[i, 0], self.states_next[i] = reward, state_next
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size):
        """batch_size distinct transitions drawn uniformly: (states, actions, rewards, states_next)."""
        i = self.rng.choice(self.size, batch_size, replace=False)
        return self.states[i], self.actions[i], self.rewards[i], self.states_next[i]


def plot_reward_history(reward_history, path):
    plt.figure()
    plt.plot(np.arange(1, len(reward_history) + 1), reward_history)
    plt.xlabel('Number of Episodes')
    plt.ylabel('Episode Reward')
    plt.title('History of Episode Reward')
    os.makedirs(os.path.dirname(path), exist_ok=True)
    plt.savefig(path)
    print(f"Reward history plotted to {shown(path)}")
    if matplotlib.get_backend().lower() != "agg":
        print("Close the plot window to go on.")
        plt.show()
    plt.close()


def make_env(env_id=ENV_ID, render_mode=None):
    """gym.make with a clear error for an unknown id or an environment A2C cannot drive."""
    try:
        with warnings.catch_warnings():
            # the handout's CartPole-v0 (200 steps); Gymnasium flags it as superseded by v1
            warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date")
            env = gym.make(env_id, render_mode=render_mode)
    except gym.error.Error as exc:
        sys.exit(f"error: cannot make the environment {env_id!r}: {exc}")
    if not (isinstance(env.observation_space, gym.spaces.Box)
            and len(env.observation_space.shape) == 1
            and isinstance(env.action_space, gym.spaces.Discrete)):
        env.close()
        sys.exit(f"error: {env_id!r} needs a vector of observations and discrete actions "
                 f"(it has {env.observation_space} and {env.action_space})")
    return env


def gif_writer():
    """A function (frames, path, fps) that writes an animated GIF, or None without Pillow/imageio."""
    try:
        from PIL import Image

        def write(frames, path, fps):
            images = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=32)
                      for f in frames]
            images[0].save(path, save_all=True, append_images=images[1:],
                           duration=round(1000 / fps), loop=0)
        return write
    except ImportError:
        pass
    try:
        import imageio.v2 as imageio

        def write(frames, path, fps):
            imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
        return write
    except ImportError:
        return None


def choose_render(render, display, can_write_gif):
    """The render mode to use ('window', 'gif' or 'none'), given whether there is a display and
    a GIF writer: 'auto' picks a window where there is a display, else a GIF; a mode that
    cannot work stops here, before any training. See A2C.resolve_render."""
    if render not in RENDER_CHOICES:
        sys.exit(f"error: unknown render mode {render!r} (choose from {', '.join(RENDER_CHOICES)})")
    if render == "auto":
        render = "window" if display else "gif"
    if render == "window" and not display:
        sys.exit("error: --render window needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
                 "use --render gif or --render none")
    if render == "gif" and not can_write_gif:
        print("note: neither Pillow nor imageio is installed, so the test episodes cannot be "
              "written as a GIF; they run without rendering (pip install pillow)")
        render = "none"
    return render


def play_test_episodes(run_actor, actor, env_id, render, seed, num_episodes, gif_path):
    """Runs run_actor(env, actor, num_episodes, ...) rendered as `render` says (a window, frames
    for gif_path, or nothing); a rendering failure only warns. See A2C.run_test_episodes."""
    render_mode = {"window": "human", "gif": "rgb_array", "none": None}[render]
    frames = []
    env = make_env(env_id, render_mode)
    try:
        run_actor(env, actor, num_episodes, render=render != "none", frames=frames, seed=seed)
    except KeyboardInterrupt:
        print("test episodes interrupted")
    except Exception as exc:  # a broken display or renderer must not lose the trained actor
        print(f"warning: the test episodes stopped: {type(exc).__name__}: {exc}")
    finally:
        env.close()
    if frames:
        try:
            os.makedirs(os.path.dirname(gif_path), exist_ok=True)
            gif_writer()(frames, gif_path, fps=env.metadata.get("render_fps", 50) / 2)
            print(f"Test episodes written to {shown(gif_path)}")
        except Exception as exc:
            print(f"warning: could not write {shown(gif_path)}: {type(exc).__name__}: {exc}")
