"""What a run reports beyond its returns, asked of the env (``envs.protocols``), never by name.

An env that knows its optimal return, scores a policy in its own terms or draws a policy
figure offers the methods of ``envs.protocols``; ``summary`` and ``write_figures`` use the
ones the trained env has and skip the rest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from envs.protocols import KnownOptimum, PolicyFigure, PolicyScores
from zospi_jax.evaluation import greedy_policy, greedy_value


def summary(trainer, state) -> dict[str, Any]:
    """``optimal_return`` and the env's own policy scores, where the env offers them."""
    raw = trainer.env_info.raw
    out: dict[str, Any] = {}
    if isinstance(raw, KnownOptimum):
        out["optimal_return"] = float(raw.optimal_return())
    if isinstance(raw, PolicyScores):
        out.update({k: float(v) for k, v in raw.policy_scores(greedy_policy(trainer, state)).items()})
    return out


def describe(trainer, summary: dict[str, Any]) -> str:
    """The env's phrase for its scores in ``summary`` ("" when it offers none)."""
    raw = trainer.env_info.raw
    return raw.describe_scores(summary) if isinstance(raw, PolicyScores) else ""


def write_figures(run_dir: Path, trainer, state, title: str) -> list[Path]:
    """The env's own figures of the trained policy into ``run_dir`` (``policy.png``); returns the paths."""
    raw = trainer.env_info.raw
    if not isinstance(raw, PolicyFigure):
        return []
    path = Path(run_dir) / "policy.png"
    raw.policy_figure(path, greedy_policy(trainer, state), greedy_value(trainer, state), title)
    return [path]
