"""``train(config)``: one run through the run driver (``driver.run``), from Python or ``zospi train``.

The driver owns the loop: progress, one metrics row per evaluation (flushed at once, so a
killed run keeps what it logged), the non-finite guard, full-state checkpoints every
``checkpoint_every`` steps and at the end (``resume_from`` continues from the newest) and, at
the end, the plots, the final parameters and a summary. All training happens inside
``training.make_trainer(config).train_chunk``, compiled once per run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from zospi_jax.analysis import outputs
from zospi_jax.run import driver
from zospi_jax.storage import checkpointing
from zospi_jax.config import Config
from zospi_jax.storage.provenance import versions  # noqa: F401  (re-exported: scripts record it)
from zospi_jax.trainer import TrainState

METRIC_FIELDS = driver.METRIC_FIELDS


@dataclass
class TrainResult:
    """What ``train`` returns."""

    state: TrainState
    """The final training state (parameters, optimiser states, replay, env states, key)."""
    metrics: dict[str, np.ndarray]
    """One array per ``ChunkMetrics`` field, one entry per evaluation, plus ``wall_time``."""
    summary: dict[str, Any]
    """Final figures: last evaluation return, wall time, and what the env reports (``diagnostics``)."""
    config: Config
    run_dir: Path | None


def train(config: Config, *, run_dir: str | Path | None = None, progress: bool = True,
          resume_from: str | Path | None = None, tensorboard: bool = True,
          log_fn: Callable[[dict], None] | None = None, env: Any = None, start_over: bool = False,
          on_ready: Callable[[], None] | None = None) -> TrainResult:
    """Trains ``config`` and returns the final state and the metrics history.

    Args:
        config: the run's settings (validated when it was built).
        run_dir: if given, a new or empty folder (created if missing) that receives
            ``config.json``, ``metrics.csv``, full-state checkpoints under ``checkpoints/``,
            ``learning_curve.png``, on the maze ``policy.png``, a saved policy with every
            checkpoint under ``policies/<env_steps>/`` (``zospi_jax.storage.policy``), TensorBoard
            event files and ``summary.json``.
        progress: show a progress bar (steps, return, steps/s, time left) on stderr.
        resume_from: a run folder to continue from its newest readable checkpoint; the run goes
            on in that folder. ``config`` may differ from the run's only in
            ``checkpointing.SAFE_FIELDS``. A folder with no checkpoint is refused unless
            ``start_over``.
        tensorboard: with ``run_dir``, also write TensorBoard event files into it.
        start_over: with ``resume_from``, a folder that holds no checkpoint yet trains its
            config from step 0.
        on_ready: called once the program is built and traced (``driver.check_program``) and a
            resume is accepted, before anything compiles or is written.
        log_fn: called with each evaluation's metrics row (a dict of floats), e.g. to send it
            to another logger.
        env: a brax ``Env`` object to train on (observations a flat vector, actions in a box);
            ``config.env`` is then only a label, recorded in ``config.json`` with the env's
            class name. The trainer wraps it as its own envs (time limit as truncation).

    Returns:
        A ``TrainResult``.

    Raises:
        checkpointing.CheckpointError: ``run_dir`` holds files of another run, or the resume is
            refused (see ``checkpointing.resume_point``); nothing was written.
        guards.NonFiniteError: a loss, Q value, reward or parameter went non-finite; the message
            names it, the step and the last good checkpoint.
    """
    if resume_from is not None:
        if run_dir is not None and Path(run_dir).resolve() != Path(resume_from).resolve():
            raise checkpointing.CheckpointError("a resumed run continues in its own folder: pass run_dir=None")
        run_dir = resume_from
    result = driver.run([config], run_dir=run_dir, resume=resume_from is not None, progress=progress, log_fn=log_fn,
                        tensorboard=tensorboard, env=env, start_over=start_over,
                        on_ready=(lambda program: on_ready()) if on_ready is not None else None)
    metrics = {k: (v[0] if v.ndim == 2 else v) for k, v in result.metrics.items()}
    summary = result.summary if result.summary is not None else outputs.summary(result)
    return TrainResult(state=result.state, metrics=metrics, summary=summary, config=config, run_dir=result.run_dir)
