"""Figures of a run: the learning curve and, on the maze, the greedy policy over its value."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_learning_curve(metrics: Mapping[str, np.ndarray], path: str | Path, *, title: str,
                        optimal_return: float | None = None) -> None:
    """Evaluation return (mean +- std over the evaluation episodes) against env steps."""
    steps, mean, std = (np.asarray(metrics[k]) for k in ("env_steps", "eval_return", "eval_return_std"))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, mean, label="greedy evaluation")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    if optimal_return is not None:
        ax.axhline(optimal_return, color="k", ls="--", lw=1, label=f"optimal ({optimal_return:.0f})")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_maze_policy(ax, positions: np.ndarray, actions: np.ndarray, values: np.ndarray,
                     regions: np.ndarray, size: float, title: str) -> None:
    """Arrows of the greedy action on a grid of positions, over the learned value."""
    side = int(round(np.sqrt(len(positions))))
    image = ax.imshow(values.reshape(side, side), origin="lower", extent=(0, size, 0, size), cmap="viridis")
    ax.quiver(positions[:, 0], positions[:, 1], actions[:, 0], actions[:, 1], color="w",
              angles="xy", scale_units="xy", scale=0.8, width=0.004)
    for (x0, y0), (x1, y1) in regions:
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="r", lw=1.5))
    ax.set_xlim(0, size)
    ax.set_ylim(0, size)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    return image


def plot_maze_policy(path: str | Path, positions, actions, values, regions, size, title: str) -> None:
    fig, ax = plt.subplots(figsize=(5.5, 5))
    image = draw_maze_policy(ax, np.asarray(positions), np.asarray(actions), np.asarray(values),
                             np.asarray(regions), size, title)
    fig.colorbar(image, ax=ax, label="Q(s, pi(s))")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_curves(curves: Mapping[str, Sequence[np.ndarray]], steps: np.ndarray | Mapping[str, Sequence[int]],
                path: str | Path, *, title: str, optimal_return: float | None = None) -> None:
    """Several methods: mean over seeds with half a standard deviation shaded. A method with
    fewer points than ``steps`` (a run cut short) is drawn over the first ones. ``steps`` is one
    x-axis for all, or one per method (methods evaluated on different grids)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for name, runs in curves.items():
        runs = np.asarray(runs)
        mean, std = runs.mean(axis=0), runs.std(axis=0)
        x = np.asarray(steps[name] if isinstance(steps, Mapping) else steps)[: len(mean)]
        ax.plot(x, mean, label=name)
        ax.fill_between(x, mean - 0.5 * std, mean + 0.5 * std, alpha=0.2)
    if optimal_return is not None:
        ax.axhline(optimal_return, color="k", ls="--", lw=1, label="optimal")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
