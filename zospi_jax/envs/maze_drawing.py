"""Drawings of the Four-Solution-Maze (``zospi_jax/envs/maze.py`` keeps the dynamics): a policy's arrows over
its value, and the frames of its greedy trajectories. Each function takes the maze object."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the non-interactive backend)


def draw_policy(maze: Any, ax, positions: np.ndarray, actions: np.ndarray, values: np.ndarray, title: str):
    """Arrows of the greedy action on a grid of positions, over the learned value; returns the image."""
    side = int(round(np.sqrt(len(positions))))
    image = ax.imshow(np.asarray(values).reshape(side, side), origin="lower", extent=(0, maze.size, 0, maze.size),
                      cmap="viridis")
    ax.quiver(positions[:, 0], positions[:, 1], actions[:, 0], actions[:, 1], color="w",
              angles="xy", scale_units="xy", scale=0.8, width=0.004)
    for (x0, y0), (x1, y1) in np.asarray(maze.regions):
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="r", lw=1.5))
    ax.set_xlim(0, maze.size)
    ax.set_ylim(0, maze.size)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    return image


def policy_figure(maze: Any, path: Path, policy: Callable[[jax.Array], jax.Array],
                  value: Callable[[jax.Array, jax.Array], jax.Array], title: str) -> None:
    """The greedy policy's arrows over its value on a 16 x 16 grid, saved to ``path``."""
    positions, actions, values = maze.policy_grid(policy, value)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    image = draw_policy(maze, ax, positions, actions, values, title)
    fig.colorbar(image, ax=ax, label="Q(s, pi(s))")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def render_frames(maze: Any, act, starts: int, steps: int, width: int, height: int) -> list[np.ndarray]:
    """One frame per step: the greedy trajectories so far from ``starts`` starts on a grid over the
    map (the first ``starts`` cells of the smallest square grid holding them), over the four
    reward regions."""
    side = math.isqrt(starts - 1) + 1
    positions0 = maze.start_grid(side)[:starts]

    @jax.jit
    def rollout(positions):
        def body(p, _):
            p = jnp.clip(p + jnp.clip(act(maze.obs_from_position(p)), -1.0, 1.0), 0.0, maze.size)
            return p, p

        _, path = jax.lax.scan(body, positions, None, length=steps)
        return jnp.concatenate([positions[None], path])

    path = np.asarray(rollout(positions0))  # [steps + 1, starts, 2]
    dpi = 100
    fig, ax = plt.subplots(figsize=(width / dpi, height / dpi), dpi=dpi)
    size = float(maze.size)
    for (x0, y0), (x1, y1) in np.asarray(maze.regions):
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:red", alpha=0.5))
    lines = [ax.plot([], [], lw=1, color="tab:blue", alpha=0.6)[0] for _ in range(starts)]
    dots = ax.scatter(path[0, :, 0], path[0, :, 1], s=8, color="k", zorder=3)
    ax.set(xlim=(0, size), ylim=(0, size), aspect="equal", xticks=[], yticks=[])
    text = "greedy policy from {} starts: step {}/{}"
    title = ax.set_title(text.format(starts, steps, steps), fontsize=9)  # the longest title, for the layout
    fig.tight_layout()
    frames = []
    for t in range(steps + 1):
        for i, line in enumerate(lines):
            line.set_data(path[: t + 1, i, 0], path[: t + 1, i, 1])
        dots.set_offsets(path[t])
        title.set_text(text.format(starts, t, steps))
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return frames
