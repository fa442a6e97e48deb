"""Optional diagnostics an env may offer, found by ``isinstance`` on these runtime Protocols.

Generic code (``zospi_jax.analysis.diagnostics``, used by ``runner.train``) asks the raw env for each and
uses what it has; no code outside ``envs/`` tests an env's name. ``policy`` below is the
greedy policy (obs [..., O] -> action [..., A]) and ``value`` the learned value of an action
((obs [N, O], action [N, A]) -> [N]).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

import jax

Policy = Callable[[jax.Array], jax.Array]
Value = Callable[[jax.Array, jax.Array], jax.Array]


@runtime_checkable
class KnownOptimum(Protocol):
    """An env whose optimal (greedy, undiscounted) evaluation return is known."""

    def optimal_return(self) -> float:
        ...


@runtime_checkable
class PolicyScores(Protocol):
    """An env that scores a greedy policy with its own measures (e.g. the maze's fraction of
    starts whose rollout ends in the nearest region)."""

    def policy_scores(self, policy: Policy) -> dict[str, float]:
        """Named scalar scores of ``policy``; they go into the run's summary."""
        ...

    def describe_scores(self, scores: dict[str, float]) -> str:
        """A short phrase for a summary line and a figure title."""
        ...


@runtime_checkable
class PolicyFigure(Protocol):
    """An env that draws a policy in its own terms (the maze: arrows over the learned value)."""

    def policy_figure(self, path: Path, policy: Policy, value: Value, title: str) -> None:
        """Writes the figure to ``path`` (a ``.png``)."""
        ...


@runtime_checkable
class RendersFrames(Protocol):
    """An env without a MuJoCo model that draws a policy's episodes itself (``zospi render``;
    the maze: trajectories from a grid of starts)."""

    render_fps: float

    def render_frames(self, act: Policy, episodes: int, steps: int, width: int, height: int) -> list:
        """uint8 [height, width, 3] frames of ``episodes`` episodes of ``act``, ``steps`` steps each."""
        ...
