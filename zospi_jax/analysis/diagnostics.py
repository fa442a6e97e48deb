"""What a run reports beyond its returns, asked of the env (``zospi_jax.envs.protocols``), never by name.

An env that knows its optimal return, scores a policy in its own terms or draws a policy
figure offers the methods of ``zospi_jax.envs.protocols``; ``summary`` and ``write_figures`` use the
ones the trained env has and skip the rest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from zospi_jax.envs.protocols import KnownOptimum, PolicyFigure, PolicyScores
from zospi_jax.analysis.evaluation import greedy_policy, greedy_value


def summary(trainer, state) -> dict[str, Any]:
    """``optimal_return``, and the env's own policy scores with ``score_text``, its phrase for
    them, where the env offers them."""
    raw = trainer.env_info.raw
    out: dict[str, Any] = {}
    if isinstance(raw, KnownOptimum):
        out["optimal_return"] = float(raw.optimal_return())
    if isinstance(raw, PolicyScores):
        scores = {k: float(v) for k, v in raw.policy_scores(greedy_policy(trainer, state)).items()}
        out.update(scores, score_text=raw.describe_scores(scores))
    return out


def write_figures(run_dir: Path, trainer, state, title: str) -> list[Path]:
    """The env's own figures of the trained policy into ``run_dir`` (``policy.png``); returns the paths."""
    raw = trainer.env_info.raw
    if not isinstance(raw, PolicyFigure):
        return []
    path = Path(run_dir) / "policy.png"
    raw.policy_figure(path, greedy_policy(trainer, state), greedy_value(trainer, state), title)
    return [path]
