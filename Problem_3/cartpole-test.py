"""The cart-pole environment with random actions, to see what the agent will have to learn.

    python cartpole-test.py                  # a window if there is a display, else a GIF
    python cartpole-test.py --render gif     # ../plots/cartpole-test.gif
    python cartpole-test.py --episodes 5 --seed 0

Each episode ends when the pole falls past 12 degrees, the cart leaves the track
(+-2.4 m) or after 200 steps; its reward (1 per step) is printed. The GIF's path is
relative to this file's folder (Problem_3), wherever it is run from.
"""
import argparse
import os
import sys
import warnings


ENV_ID = "CartPole-v0"
GIF_PATH = "../plots/cartpole-test.gif"
RENDER_CHOICES = ("auto", "window", "gif", "none")
MAX_STEPS = 1000  # per episode, for environments without a time limit
HERE = os.path.dirname(os.path.abspath(__file__))  # GIF_PATH is relative to this folder


def has_display():
    """Whether a window can be opened (an X11 or Wayland session, or macOS / Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


if not has_display():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame draws GIF frames off-screen
import gymnasium as gym
import numpy as np


def half_size(frame):
    """Halves an H x W x 3 frame by averaging each 2 x 2 block of pixels (area averaging, as
    Pillow's Image.reduce(2)): every other pixel would drop the 1-pixel track line."""
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    blocks = frame[:h, :w].reshape(h // 2, 2, w // 2, 2, -1).astype(np.float32)
    return np.rint(blocks.mean(axis=(1, 3))).astype(np.uint8)


def save_gif(frames, path, fps):
    """Writes frames (H x W x 3 uint8) as an animated GIF; False without Pillow or imageio."""
    try:
        from PIL import Image
    except ImportError:
        try:
            import imageio.v2 as imageio
        except ImportError:
            return False
        imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
        return True
    images = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=32)
              for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return True


def main(argv=None):
    parser = argparse.ArgumentParser(description="Run CartPole with random actions, rendered.")
    parser.add_argument("--episodes", type=int, default=3, help="number of episodes (default: 3)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    parser.add_argument("--render", choices=RENDER_CHOICES, default="auto",
                        help=f"a window, {GIF_PATH}, or nothing; auto = window if there is a "
                             "display, else gif")
    parser.add_argument("--env", default=ENV_ID, help="gymnasium environment id (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    render = args.render
    if render == "auto":
        render = "window" if has_display() else "gif"
    if render == "window" and not has_display():
        parser.error("--render window needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
                     "use --render gif or --render none")

    render_mode = {"window": "human", "gif": "rgb_array", "none": None}[render]
    try:
        with warnings.catch_warnings():
            # the handout's CartPole-v0 (200 steps); Gymnasium flags it as superseded by v1
            warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date")
            env = gym.make(args.env, render_mode=render_mode)
    except gym.error.Error as exc:
        sys.exit(f"error: cannot make the environment {args.env!r}: {exc}")

    frames = []
    env.action_space.seed(args.seed)
    try:
        for episode in range(args.episodes):
            env.reset(seed=args.seed if episode == 0 else None)
            total_reward, done, steps, terminated = 0., False, 0, False
            while not done and steps < MAX_STEPS:
                if render == "gif":
                    frames.append(half_size(env.render()))  # half size keeps the GIF small
                _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                total_reward += reward
                done, steps = terminated or truncated, steps + 1
            print(f"Episode {episode + 1}/{args.episodes}: reward {total_reward:5.1f}, {steps:3d} steps"
                  f"{', failed' if terminated else ''}")
    except KeyboardInterrupt:
        print("interrupted")
    finally:
        env.close()

    if frames:
        gif_path = os.path.join(HERE, GIF_PATH)
        os.makedirs(os.path.dirname(gif_path), exist_ok=True)
        if save_gif(frames, gif_path, fps=env.metadata.get("render_fps", 50)):
            try:
                shown = os.path.relpath(gif_path)
            except ValueError:  # Windows: on another drive
                shown = gif_path
            print(f"Episodes written to {shown}")
        else:
            print("note: neither Pillow nor imageio is installed, so no GIF was written "
                  "(pip install pillow)")


if __name__ == "__main__":
    main()
