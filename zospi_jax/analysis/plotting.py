"""Figures of a run: the learning curve, and several methods' curves (env-specific figures
come from the env itself, ``zospi_jax.envs.protocols.PolicyFigure``)."""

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
    finish_curves(fig, ax, path, title)


def finish_curves(fig, ax, path: str | Path, title: str, ylabel: str = "evaluation return") -> None:
    """Labels a figure of ``ylabel`` (evaluation return) against env steps, saves it to ``path``
    and closes it."""
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
