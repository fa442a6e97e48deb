"""``train(config)``: the thin Python loop around the jitted chunks, with progress and files.

The loop only moves between chunks: it shows progress, appends one metrics row per
evaluation (flushed at once, so a killed run keeps what it logged), stops the run if the
state's non-finite flag is set (``guards``), writes full-state checkpoints every
``checkpoint_every`` steps and at the end (``checkpointing``; ``resume_from`` continues from
the newest) and, at the end, writes the plots, the final parameters and a summary. All
training happens inside
``training.make_trainer(config).train_chunk``, compiled once per run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import platform
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import jax
import numpy as np

from zospi_jax import checkpointing, diagnostics, guards
from zospi_jax.config import Config
from zospi_jax.training import ChunkMetrics, TrainState, make_trainer

METRIC_FIELDS = tuple(f.name for f in dataclasses.fields(ChunkMetrics))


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


def versions() -> dict[str, str]:
    """Versions of the libraries that decide results, recorded with every run."""
    out = {"python": platform.python_version()}
    for name in ("jax", "jaxlib", "flax", "optax", "brax", "mujoco", "mujoco-mjx", "flashbax", "orbax-checkpoint"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["device"] = str(jax.devices()[0].device_kind)
    return out


class MetricsLog:
    """Appends one CSV row per evaluation and flushes it immediately."""

    def __init__(self, path: Path):
        self.path = path
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=[*METRIC_FIELDS, "wall_time"])
        if path.stat().st_size == 0:
            self._writer.writeheader()

    def append(self, row: dict[str, float]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _progress(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, disable=not enabled,
                dynamic_ncols=True, file=sys.stderr, smoothing=0.3)


def train(config: Config, *, run_dir: str | Path | None = None, progress: bool = True,
          resume_from: str | Path | None = None, env: Any = None) -> TrainResult:
    """Trains ``config`` and returns the final state and the metrics history.

    Args:
        config: the run's settings (validated when it was built).
        run_dir: if given, a new or empty folder (created if missing) that receives
            ``config.json``, ``metrics.csv``, full-state checkpoints under ``checkpoints/``,
            ``learning_curve.png``, ``policy.png`` where the env draws one, the final parameters under
            ``params/`` (orbax) and ``summary.json``.
        progress: show a progress bar (steps, return, steps/s, time left) on stderr.
        resume_from: a run folder to continue from its newest complete checkpoint (from the
            start if it has none yet); the run goes on in that folder. ``config`` may differ
            from the run's only in ``checkpointing.SAFE_FIELDS``.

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
    run_dir = Path(run_dir) if run_dir is not None else None
    trainer = make_trainer(config, env)
    env_class = type(trainer.env_info.raw).__name__
    hp = config.hyperparams()
    train_chunk = jax.jit(trainer.train_chunk)
    key = jax.random.PRNGKey(config.seed)
    fields = (*METRIC_FIELDS, "wall_time")
    point = None
    if resume_from is not None:
        point = checkpointing.resume_point(run_dir, config, jax.eval_shape(trainer.init, key, hp), versions(), fields)
    elif run_dir is not None:
        checkpointing.claim_new_run_dir(run_dir)
    state = point.state if point is not None and point.state is not None else jax.jit(trainer.init)(key, hp)
    history: dict[str, list[float]] = point.history if point is not None else {k: [] for k in fields}

    log = store = None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        checkpointing.write_run_config(run_dir, config, versions(), point.resumes if point is not None else [],
                                       env_class=env_class)
        if point is not None:
            checkpointing.rewrite_metrics(run_dir / "metrics.csv", history)
        log = MetricsLog(run_dir / "metrics.csv")
        store = checkpointing.Checkpointer(run_dir, config.keep_checkpoints)
    last_checkpoint = point.checkpoint if point is not None else None

    def checkpoint():
        meta = {"config": config.to_dict(), "versions": versions(), "metrics": history,
                "wall_time": history["wall_time"][-1] if history["wall_time"] else 0.0,
                "resumes": point.resumes if point is not None else []}
        return store.save(state, meta)

    chunk_steps = config.iterations_per_chunk * config.num_envs
    steps = int(state.env_steps)
    start = time.perf_counter() - (point.wall_time if point is not None else 0.0)
    bar = _progress(config.num_chunks * chunk_steps, progress)
    bar.update(steps)
    try:
        for _ in range(steps // chunk_steps, config.num_chunks):
            state, chunk_metrics = train_chunk(state, hp)
            row = {k: float(v) for k, v in dataclasses.asdict(jax.device_get(chunk_metrics)).items()}
            row["wall_time"] = time.perf_counter() - start
            for k, v in row.items():
                history[k].append(v)
            if log is not None:
                log.append(row)
            if int(state.nonfinite):
                where = (f"last good checkpoint: {last_checkpoint}" if last_checkpoint is not None
                         else "no checkpoint was written before it")
                raise guards.NonFiniteError(
                    f"{guards.message(state.nonfinite, state.nonfinite_step)}; the run stopped ({where})")
            previous, steps = steps, int(state.env_steps)
            if store is not None and checkpointing.due(previous, steps, config.checkpoint_every):
                last_checkpoint = checkpoint()
            bar.set_postfix(eval_return=f"{row['eval_return']:.1f}", train_return=f"{row['train_return']:.1f}",
                            refresh=False)
            bar.update(chunk_steps)
        if store is not None and (last_checkpoint is None or last_checkpoint.name != str(steps)):
            last_checkpoint = checkpoint()
    finally:
        bar.close()
        if log is not None:
            log.close()
        if store is not None:
            store.close()

    metrics = {k: np.asarray(v) for k, v in history.items()}
    summary: dict[str, Any] = {
        "env": config.env, "env_class": env_class, "algo": config.algo, "seed": config.seed,
        "env_steps": int(metrics["env_steps"][-1]),
        "final_eval_return": float(metrics["eval_return"][-1]),
        "best_eval_return": float(np.max(metrics["eval_return"])),
        "wall_time_s": float(metrics["wall_time"][-1]),
    }
    summary.update(diagnostics.summary(trainer, state))
    if run_dir is not None:
        _write_outputs(run_dir, trainer, state, metrics, summary, config)
    return TrainResult(state=state, metrics=metrics, summary=summary, config=config, run_dir=run_dir)


def save_params(path: Path, state: TrainState) -> None:
    """Final actor and critic parameters (and their targets) with orbax."""
    import orbax.checkpoint as ocp

    params = {"actor": state.actor_params, "actor_target": state.actor_target,
              "critic": state.critic_params, "critic_target": state.critic_target}
    ocp.PyTreeCheckpointer().save(path.resolve(), jax.device_get(params), force=True)


def _write_outputs(run_dir, trainer, state, metrics, summary, config) -> None:
    from zospi_jax import plotting

    title = f"{config.algo} on {config.env} (seed {config.seed})"
    plotting.plot_learning_curve(metrics, run_dir / "learning_curve.png", title=title,
                                 optimal_return=summary.get("optimal_return"))
    diagnostics.write_figures(run_dir, trainer, state, f"{config.algo}, seed {config.seed}"
                              + (f": {summary['score_text']}" if "score_text" in summary else ""))
    save_params(run_dir / "params", state)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
