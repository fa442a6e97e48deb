"""``zospi render``: a video of a saved greedy policy.

Brax/MJX tasks: the episodes run jitted and keep each step's joint positions and velocities
(``pipeline_state.q``/``qd``, the same on every brax backend); after the rollout, outside
jit, MuJoCo's own ``mujoco.Renderer`` draws them on the env's ``MjModel`` through the
model's tracking camera. Headless, MuJoCo needs an EGL context (``MUJOCO_GL=egl``, which
``zospi_jax`` sets when no display is present) and, on Debian/Ubuntu, Mesa's software
renderer (``GL_PACKAGES``). An env without physics may draw its own frames
(``zospi_jax.envs.protocols.RendersFrames``): the maze plots the trajectories from a grid of starts over
its four reward regions, one frame per step.

Videos are MP4 (H.264) where an ffmpeg binary is present (imageio-ffmpeg bundles one),
otherwise GIF.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from zospi_jax.envs.protocols import RendersFrames
from zospi_jax.analysis.evaluate_saved import env_for
from zospi_jax.storage.policy import PolicyError, read_policy

GL_PACKAGES = "libegl1 libgl1-mesa-dri libegl-mesa0"
VIDEO_FPS = 30
"""Brax tasks are drawn every k-th physics step so that the video plays near real time at about this rate."""


class RenderError(RuntimeError):
    """A video cannot be made here; the message says what to install or change."""


def render_policy(path: str | Path, out: str | Path, *, episodes: int | None = None, steps: int | None = None,
                  step: int | None = None, member: int | None = None, seed: int = 0, width: int = 480,
                  height: int = 360) -> Path:
    """Renders the greedy policy saved in ``path`` to a video file.

    Args:
        path: a run or policy folder (``zospi_jax.storage.policy.load_policy``).
        out: the video file; ``.gif`` asks for a GIF, anything else for MP4 (written as
            ``.gif`` beside it where no ffmpeg is present).
        episodes: Brax tasks: episodes one after another (default 1); the maze: starts on a grid
            over the map, drawn together (default 64, an 8 x 8 grid).
        steps: at most this many steps per episode (default: the env's episode length).
        step, member: which saved policy (as ``load_policy``).
        seed: seed of the Brax episodes' resets.
        width, height: frame size in pixels.

    Returns:
        The file written (its suffix says MP4 or GIF).

    Raises:
        PolicyError: no usable policy, or bad arguments.
        RenderError: no OpenGL context for MuJoCo (the message names the packages to install).
    """
    frames, fps = render_frames(path, episodes=episodes, steps=steps, step=step, member=member, seed=seed,
                                width=width, height=height)
    return write_video(frames, out, fps)


def render_frames(path: str | Path, *, episodes: int | None = None, steps: int | None = None,
                  step: int | None = None, member: int | None = None, seed: int = 0, width: int = 480,
                  height: int = 360) -> tuple[list[np.ndarray], float]:
    """The frames (uint8 [height, width, 3]) ``render_policy`` writes and their frame rate."""
    for name, value in (("episodes", episodes), ("steps", steps)):
        if value is not None and value < 1:
            raise PolicyError(f"{name} must be >= 1, got {value}")
    if width < 16 or height < 16:
        raise PolicyError(f"width and height must be >= 16 pixels, got {width} x {height}")
    saved = read_policy(path, step=step, member=member)
    info = env_for(saved)
    act = saved.act_fn()
    steps = min(steps or info.episode_length, info.episode_length)
    if isinstance(info.raw, RendersFrames):  # an env that draws itself (the maze)
        return info.raw.render_frames(act, episodes or 64, steps, width, height), info.raw.render_fps
    if not hasattr(info.raw, "sys"):
        raise PolicyError(f"env {saved.config.env!r} has nothing to draw (neither a MuJoCo model nor frames "
                          "of its own, zospi_jax.envs.protocols.RendersFrames)")
    return brax_frames(info, act, episodes or 1, steps, seed, width, height)


def brax_frames(info, act, episodes: int, steps: int, seed: int, width: int, height: int):
    """Frames of ``episodes`` greedy episodes, each up to its end or ``steps`` steps."""
    env = info.env
    dt = float(info.raw.dt)
    every = max(1, round(1.0 / (dt * VIDEO_FPS)))

    @jax.jit
    def rollout(key):
        def body(state, _):
            state = env.step(state, act(state.obs))
            return state, (state.pipeline_state.q, state.pipeline_state.qd, state.done)

        start = env.reset(key)
        _, (q, qd, done) = jax.lax.scan(body, start, None, length=steps)
        return (jnp.concatenate([start.pipeline_state.q[None], q]),
                jnp.concatenate([start.pipeline_state.qd[None], qd]), done)

    trajectories = [jax.device_get(rollout(k)) for k in jax.random.split(jax.random.PRNGKey(seed), episodes)]
    model = info.raw.sys.mj_model
    renderer = open_renderer(model, width, height)
    import mujoco

    camera = _camera(model)
    data = mujoco.MjData(model)
    frames = []
    try:
        for q, qd, done in trajectories:
            ended = np.flatnonzero(np.asarray(done) > 0)
            last = int(ended[0]) + 1 if ended.size else steps  # q[t] is the state after t steps
            for t in [*range(0, last, every), last]:
                data.qpos, data.qvel = q[t], qd[t]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=camera)
                frames.append(np.array(renderer.render()))
    finally:
        renderer.close()
    return frames, 1.0 / (dt * every)


def _camera(model):
    """The model's own ``track`` camera (every brax locomotion task defines one, following the
    torso), else a free camera tracking the root body from the side."""
    import mujoco

    if any(model.camera(i).name == "track" for i in range(model.ncam)):
        return "track"
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = 1
    camera.distance, camera.elevation, camera.azimuth = 0.75 * float(model.stat.extent), -10.0, 90.0
    return camera


def open_renderer(model, width: int, height: int):
    """``mujoco.Renderer`` for ``model``, or a ``RenderError`` naming what to install. The model's
    offscreen buffer is enlarged when the frame is bigger than it (MuJoCo refuses otherwise)."""
    import os

    import mujoco

    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # missing libraries surface as ImportError, AttributeError or mujoco.FatalError
        text = str(err).strip().splitlines()
        raise RenderError(
            f"MuJoCo cannot open an OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}: "
            f"{type(err).__name__}{': ' + text[0][:160] if text else ''}); headless rendering needs EGL with "
            f"Mesa's software renderer: apt-get install {GL_PACKAGES}") from None


def ffmpeg_available() -> bool:
    """Whether imageio can write MP4 here (imageio-ffmpeg's bundled binary or one on PATH)."""
    try:
        import imageio_ffmpeg

        return Path(imageio_ffmpeg.get_ffmpeg_exe()).exists()
    except (ImportError, RuntimeError):
        return False


def write_video(frames: list[np.ndarray], out: str | Path, fps: float) -> Path:
    """Writes ``frames`` as MP4 (or GIF: asked for by a ``.gif`` suffix, or without ffmpeg)."""
    import imageio.v2 as imageio

    if not frames:
        raise PolicyError("no frames to write")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() != ".gif" and ffmpeg_available():
        out = out if out.suffix else out.with_suffix(".mp4")
        # Even sides for H.264's yuv420p; macro_block_size=1 keeps imageio from resizing.
        h, w = (s - s % 2 for s in frames[0].shape[:2])
        with imageio.get_writer(out, fps=fps, codec="libx264", macro_block_size=1, quality=7) as writer:
            for frame in frames:
                writer.append_data(np.ascontiguousarray(frame[:h, :w]))
        return out
    out = out.with_suffix(".gif")
    imageio.mimsave(out, frames, duration=1000.0 / fps, loop=0)
    return out
