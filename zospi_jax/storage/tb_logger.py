"""TensorBoard event files beside a run's ``metrics.csv`` (``tensorboard --logdir runs``).

One ``TensorBoardLogger`` per run folder writes, at each chunk's env step, the row
``runner.train`` appends to ``metrics.csv`` under the tags of ``TAGS`` plus the training
speed (``perf/steps_per_s``: env steps over wall time since the previous row), and once, at
the start of a fresh run, the config as TensorBoard hyper-parameters (the HPARAMS tab) with
the final evaluation return as their metric. ``tensorboardX`` writes the files (brax depends
on it already); nothing here needs TensorFlow.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

TAGS = {
    "eval_return": "eval/return",
    "eval_return_std": "eval/return_std",
    "train_return": "train/return",
    "critic_loss": "loss/critic",
    "actor_loss": "loss/actor",
    "q_mean": "q/mean",
    "wall_time": "perf/wall_time_s",
}
"""metrics.csv column -> TensorBoard tag."""
STEPS_PER_S = "perf/steps_per_s"


class TensorBoardLogger:
    """Writes a run's metrics rows as TensorBoard scalars.

    Args:
        log_dir: the folder of the event files (the run folder).
        hparams: the run's config fields, written once as hyper-parameters; None on a resumed
            run, whose first call wrote them.
        purge_step: on a resume, the checkpoint's env step + 1: TensorBoard then drops the
            events the stopped run wrote after the checkpoint, which the resumed run writes again.
        previous: the last row before this logger's first one (a resume), for the speed.
    """

    def __init__(self, log_dir: str | Path, hparams: Mapping[str, Any] | None = None, *,
                 purge_step: int | None = None, previous: Mapping[str, float] | None = None):
        from tensorboardX import SummaryWriter

        self._writer = SummaryWriter(str(log_dir), purge_step=purge_step, flush_secs=10)
        self._last = (float(previous["env_steps"]), float(previous["wall_time"])) if previous else (0.0, 0.0)
        if hparams is not None:
            self._write_hparams(hparams)

    def _write_hparams(self, hparams: Mapping[str, Any]) -> None:
        """Into this writer's own event file: ``SummaryWriter.add_hparams`` would open a second
        run folder per call, which TensorBoard lists as a separate run."""
        from tensorboardX.summary import hparams as hparams_summary

        plain = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in hparams.items()}
        writer = self._writer._get_file_writer()
        for summary in hparams_summary(plain, {TAGS["eval_return"]: math.nan}):
            writer.add_summary(summary)

    def log(self, row: Mapping[str, float]) -> None:
        """Writes one metrics row (``runner.train``'s, with ``env_steps`` and ``wall_time``). A value
        that is not finite is left out (``metrics.csv`` keeps it): a diagnostic is NaN in a chunk
        without an actor step, such as the random warm-up, and a run that goes non-finite stops
        with its own message."""
        step = int(row["env_steps"])
        for column, value in row.items():
            if column not in ("env_steps", "member") and math.isfinite(float(value)):
                # the algorithm's own columns as diagnostics/<name>
                self._writer.add_scalar(TAGS.get(column, f"diagnostics/{column}"), float(value), step)
        steps, wall = float(row["env_steps"]), float(row["wall_time"])
        if wall > self._last[1]:
            self._writer.add_scalar(STEPS_PER_S, (steps - self._last[0]) / (wall - self._last[1]), step)
        self._last = (steps, wall)

    def close(self) -> None:
        self._writer.close()


def for_run(run_dir: str | Path, config_values: Mapping[str, Any], history: Mapping[str, list[float]],
            resumed: bool) -> TensorBoardLogger:
    """The logger of a run folder that ``runner.train`` starts or resumes with ``history`` (the
    rows so far): a resume purges the stopped run's events after the checkpoint and keeps the
    hyper-parameters its first call wrote."""
    rows = len(history.get("env_steps", []))
    last = {k: history[k][-1] for k in ("env_steps", "wall_time")} if rows else None
    purge = (int(last["env_steps"]) + 1 if last else 0) if resumed else None
    return TensorBoardLogger(run_dir, None if resumed else config_values, purge_step=purge, previous=last)
