"""Interval statistics over seeds and tasks: the interquartile mean and the probability of
improvement with 95% stratified-bootstrap intervals (Agarwal et al., 2021, "Deep RL at the edge
of the statistical precipice").

The same computations as ``rliable`` 1.2.0 (``metrics.aggregate_iqm``,
``metrics.probability_of_improvement``, ``library.get_interval_estimates`` with its default
percentile intervals); ``tests/test_stats.py`` checks the point estimates against
``rliable.metrics`` and the intervals against the bootstrap's definition (``rliable.library``
needs ``arch``, which does not import beside pandas 3). They are written out here because
rliable needs ``arch``, ``pandas`` and ``seaborn``, which the GPU machine's training calls do not
have, and because tasks here may have different numbers of seeds (a run still being extended),
which rliable's runs x tasks matrices cannot hold: every function takes one score array per task.

A bootstrap draw resamples each task's runs with replacement, within the task (stratified), and
for two methods independently of each other. Draws use a fixed seed, so a table rebuilt from the
same run files is the same table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.stats

REPS = 10_000
"""Bootstrap draws per interval (rliable's default is 50,000; at 10,000 the interval ends of
10-seed score sets move by well under one unit of their last printed digit between seeds)."""


def _tasks(scores: Sequence[Sequence[float]] | np.ndarray) -> list[np.ndarray]:
    tasks = [np.asarray(s, dtype=np.float64).ravel() for s in scores]
    if not tasks or any(t.size == 0 for t in tasks):
        raise ValueError("scores: need at least one task, each with at least one run")
    return tasks


def iqm(scores: Sequence[Sequence[float]]) -> float:
    """Interquartile mean (25% trimmed mean) of every run of every task pooled, as
    ``rliable.metrics.aggregate_iqm``. ``scores``: one array of runs per task."""
    return float(scipy.stats.trim_mean(np.concatenate(_tasks(scores)), 0.25))


def probability_of_improvement(x: Sequence[Sequence[float]], y: Sequence[Sequence[float]]) -> float:
    """P(X > Y): per task, the chance that a run of X scores above a run of Y (ties count one
    half: the Mann-Whitney U statistic over the number of pairs), averaged over tasks, as
    ``rliable.metrics.probability_of_improvement``. ``x``, ``y``: one array of runs per task."""
    x, y = _tasks(x), _tasks(y)
    if len(x) != len(y):
        raise ValueError(f"x has {len(x)} tasks and y {len(y)}; they must match")
    return float(np.mean([_pairwise(a[None], b[None])[0] for a, b in zip(x, y)]))


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(a > b) per leading index: ``a`` [draws, n], ``b`` [draws, m]."""
    diff = a[:, :, None] - b[:, None, :]
    return np.mean((diff > 0) + 0.5 * (diff == 0), axis=(1, 2))


def _resample(task: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    return task[rng.integers(0, task.size, size=(reps, task.size))]


def interval(metric: Callable[[list[np.ndarray]], np.ndarray], *groups, reps: int = REPS, size: float = 0.95,
             seed: int = 0) -> tuple[float, float]:
    """Percentile interval of ``metric`` over stratified bootstrap draws. Each group (a method's
    scores, one array of runs per task) is resampled per task and independently of the other
    groups; ``metric`` receives one [reps, runs] array per task per group (groups concatenated in
    order) and returns [reps] values."""
    rng = np.random.default_rng(seed)
    draws = [_resample(task, reps, rng) for group in groups for task in _tasks(group)]
    values = metric(draws)
    tail = 100 * (1 - size) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def iqm_interval(scores: Sequence[Sequence[float]], **options) -> tuple[float, tuple[float, float]]:
    """The IQM of ``scores`` (one array of runs per task) and its 95% stratified-bootstrap interval."""
    low_high = interval(lambda draws: scipy.stats.trim_mean(np.concatenate(draws, axis=1), 0.25, axis=1),
                        scores, **options)
    return iqm(scores), low_high


def improvement_interval(x: Sequence[Sequence[float]], y: Sequence[Sequence[float]],
                         **options) -> tuple[float, tuple[float, float]]:
    """P(X > Y) (``probability_of_improvement``) and its 95% stratified-bootstrap interval, X's and
    Y's runs resampled independently within each task."""
    point = probability_of_improvement(x, y)
    tasks = len(x)
    low_high = interval(lambda d: np.mean([_pairwise(d[i], d[tasks + i]) for i in range(tasks)], axis=0),
                        x, y, **options)
    return point, low_high


def last_mean(curves: Sequence[Sequence[float]], last: int = 3) -> np.ndarray:
    """Per run, the mean of its last ``last`` evaluations (fewer where a curve is shorter): less
    noisy than one final evaluation of a policy that is still moving."""
    return np.asarray([np.mean(np.asarray(c, dtype=np.float64)[-last:]) for c in curves])
