"""The run driver: the one chunked training loop behind every entry point.

``run(members, ...)`` trains one or more members (configs that share every static field) chunk
by chunk: ``config.eval_every`` env steps of the jitted ``train_chunk`` (collect, learn, then
one greedy evaluation), then back to Python. Between chunks, and only there, it

* shows one progress bar over the run (steps, evaluation return, time left);
* appends one metrics row per member to ``metrics.csv`` (flushed at once) and hands the row
  to ``log_fn``; ``on_chunk`` gets the whole chunk (metrics of every member, timings, state);
* stops a single run whose non-finite flag is set (``guards``); a population records the
  member and goes on, since its other members are still sound;
* writes full-state checkpoints (``checkpointing``) every ``checkpoint_every`` steps and at
  the end, and resumes exactly from the newest one;
* at the end writes the saved policy, the figures and ``summary.json``.

Who calls it: ``runner.train`` (``zospi train``, ``train(config)``), ``population.train_group``
(``train_population``, ``zospi sweep``), ``experiments/locomotion.py`` and
``experiments/maze_experiment.py``. None of them has a loop, a saver or resume logic of its own.

Members: one member is compiled as the plain ``jit(train_chunk)`` on one device, so that a run
of one costs what it costs alone. Several are ``jit(vmap(train_chunk))`` with the step counters
shared (``training.population_axes``), the member axis sharded over the local devices and
padded with copies of member 0 to a multiple of the device count (the copies never leave the
driver: checkpoints, metrics and results hold the real members only).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from zospi_jax.core import guards
from zospi_jax.storage import checkpointing, policy, tb_logger
from zospi_jax.algos import get_algorithm
from zospi_jax.config import Config, ConfigError
from zospi_jax.run.members import check_static, stack_inputs
from zospi_jax.storage.provenance import versions
from zospi_jax.core.training import ChunkMetrics, Trainer, TrainState, make_trainer, population_axes

METRIC_FIELDS = tuple(f.name for f in dataclasses.fields(ChunkMetrics) if f.name != "diagnostics")
"""The metrics every run reports; the algorithm's diagnostics follow them (``diagnostic_names``)."""


def diagnostic_names(config: Config) -> tuple[str, ...]:
    """The diagnostics columns of ``config``'s runs (``Algorithm.diagnostics``; none when off)."""
    return get_algorithm(config.algo).diagnostics if config.diagnostics else ()
POPULATION_AXIS = "population"


# --- the compiled program ---------------------------------------------------------------------
@dataclass
class Program:
    """The members' compiled chunk and their initial state, placed on the devices."""

    trainer: Trainer
    members: list[Config]
    hp: Any
    """``HyperParams`` (leaves ``[padded]`` for a population)."""
    keys: jax.Array
    init: Any
    """``(keys, hp) -> state``, jitted, placing the state as ``chunk`` wants it."""
    chunk: Any
    """The jitted ``train_chunk`` (vmapped for a population); ``chunk.lower(state, hp).compile()``."""
    population: bool
    padded: int
    devices: list
    axes: Any
    """``in_axes`` of the state (``population_axes``), or None for a single run."""
    state_sharding: Any
    """Where the state's leaves live (per member, or shared for the step counters)."""

    @property
    def size(self) -> int:
        return len(self.members)

    def unpad(self, state: TrainState) -> TrainState:
        """The real members of a padded population state."""
        if not self.population or self.padded == self.size:
            return state
        return jax.tree.map(lambda x, a: x if a is None else x[:self.size], state, self.axes)

    def pad(self, state: TrainState) -> TrainState:
        """A restored population state, padded again with copies of member 0 (which is what the
        padding members are: copies of member 0's key and hyper-parameters from the start)."""
        if not self.population or self.padded == self.size:
            return state
        extra = self.padded - self.size
        return jax.tree.map(lambda x, a: x if a is None else np.concatenate([x, np.repeat(x[:1], extra, 0)]),
                            state, self.axes)

    def abstract_state(self) -> TrainState:
        """Shapes of the (unpadded) state, for restoring checkpoints."""
        if not self.population:
            return jax.eval_shape(self.trainer.init, self.keys, self.hp)
        return self.unpad(jax.eval_shape(self.init, self.keys, self.hp))


def prepare(members: Sequence[Config], *, devices: Sequence[jax.Device] | None = None,
            trainer: Trainer | None = None, env: Any = None) -> Program:
    """Builds the members' program without compiling or running it.

    Args:
        members: configs that share every static field (seeds and traced fields may differ).
        devices: the devices to shard a population over (default: all local devices).
        trainer: a trainer built for ``members[0]`` (default: ``make_trainer(members[0], env)``).
        env: a brax ``Env`` object to train on instead of the registered ``config.env``.

    Raises:
        ConfigError: no member, or members differing in a static field.
    """
    members = list(members)
    check_static(members)
    devices = list(devices or jax.local_devices())
    trainer = trainer or make_trainer(members[0], env)
    keys, hp = stack_inputs(members)
    if len(members) == 1:
        keys, hp = jax.device_put((keys[0], jax.tree.map(lambda x: x[0], hp)), devices[0])
        return Program(trainer, members, hp, keys, jax.jit(trainer.init), jax.jit(trainer.train_chunk, donate_argnums=0),
                       False, 1, devices[:1], None, jax.sharding.SingleDeviceSharding(devices[0]))
    used = devices[:min(len(members), len(devices))]
    padded = math.ceil(len(members) / len(used)) * len(used)
    keys, hp = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[:1], padded - len(members), axis=0)]),
                            (keys, hp))
    mesh = Mesh(np.asarray(used), (POPULATION_AXIS,))
    per_member = NamedSharding(mesh, PartitionSpec(POPULATION_AXIS))
    shared = NamedSharding(mesh, PartitionSpec())
    keys, hp = jax.device_put((keys, hp), per_member)
    axes = population_axes(jax.eval_shape(jax.vmap(trainer.init), keys, hp))
    state_sharding = jax.tree.map(lambda a: shared if a is None else per_member, axes,
                                  is_leaf=lambda a: a is None)
    init = jax.jit(jax.vmap(trainer.init, out_axes=axes), out_shardings=state_sharding)
    chunk = jax.jit(jax.vmap(trainer.train_chunk, in_axes=(axes, 0), out_axes=(axes, 0)),
                    out_shardings=(state_sharding, per_member), donate_argnums=0)
    return Program(trainer, members, hp, keys, init, chunk, True, padded, used, axes, state_sharding)


# --- results ------------------------------------------------------------------------------------
@dataclass
class ChunkReport:
    """What ``on_chunk`` receives after every chunk."""

    chunk: int
    """Index of the chunk just run (0-based, over the whole run)."""
    env_steps: int
    metrics: dict[str, np.ndarray]
    """One ``[members]`` array per ``ChunkMetrics`` field."""
    chunk_s: float
    train_s: float
    """Seconds in training chunks so far, over every call of a resumed run."""
    complete: bool
    state: TrainState
    history: dict[str, np.ndarray]
    """Every evaluation so far (earlier calls of a resumed run included), as ``RunResult.metrics``."""


@dataclass
class RunResult:
    """What ``run`` returns."""

    members: list[Config]
    state: TrainState
    """The final state; leaves carry a leading member axis when several members ran."""
    metrics: dict[str, np.ndarray]
    """One ``[members, evaluations]`` array per ``ChunkMetrics`` field, plus ``wall_time``
    ``[evaluations]`` (seconds since the run started, over every call)."""
    program: Program
    run_dir: Path | None
    compile_s: float
    train_s: float
    complete: bool
    resumes: list[dict]
    nonfinite: list[str | None]
    """Per member: what went non-finite and when, or None."""
    summary: dict[str, Any] | None = None
    """``outputs.summary`` of a finished run that wrote its outputs, else None."""


# --- the loop -----------------------------------------------------------------------------------
def run(members: Sequence[Config], *, run_dir: str | Path | None = None, resume: bool = False,
        progress: bool = True, log_fn: Callable[[dict], None] | None = None,
        on_chunk: Callable[[ChunkReport], None] | None = None, max_chunks: int = 0,
        checkpoint: bool | None = None, checkpoint_every: int | None = None, keep_checkpoints: int | None = None,
        remove_checkpoints_when_done: bool = False, write_outputs: bool = True, tensorboard: bool = True,
        devices: Sequence[jax.Device] | None = None, trainer: Trainer | None = None, env: Any = None,
        desc: str | None = None) -> RunResult:
    """Trains ``members`` chunk by chunk (see the module docstring).

    Args:
        members: one config, or several sharing every static field (a population).
        run_dir: the run folder: a new or empty folder (created if missing) or, with
            ``resume``, a run folder to continue. None: nothing is written.
        resume: continue ``run_dir`` from its newest checkpoint (from the start if it has none);
            the members may differ from the saved ones only in ``checkpointing.SAFE_FIELDS``.
        progress: one progress bar on stderr.
        log_fn: called with every metrics row (one per member and chunk; a population's rows
            carry ``member``).
        on_chunk: called with a ``ChunkReport`` after every chunk.
        max_chunks: stop after this many chunks of this call (0: run to the end); a later
            ``resume`` goes on from the last checkpoint.
        checkpoint: write full-state checkpoints (default: whenever there is a run folder).
        checkpoint_every: env steps between checkpoints (default ``config.checkpoint_every``;
            0: only at the end of the call).
        keep_checkpoints: how many to keep (default ``config.keep_checkpoints``).
        remove_checkpoints_when_done: delete the checkpoints once the run is complete (a run
            that will not be continued need not keep its replay buffer on disk).
        write_outputs: at the end, write the saved policy, figures and ``summary.json``.
        tensorboard: with a run folder, also write TensorBoard event files into it (one run;
            a population's rows are in ``metrics.csv``).
        devices: devices to shard a population over.
        trainer: a trainer for ``members[0]`` (default: built from it).
        env: a brax ``Env`` object to train on (``config.env`` is then only a label, recorded
            in ``config.json`` with the env's class name).
        desc: the progress bar's label.

    Raises:
        checkpointing.CheckpointError: ``run_dir`` holds another run, or the resume is refused
            (nothing was written).
        guards.NonFiniteError: a single run went non-finite (the message names what, when, and
            the last good checkpoint).
    """
    members = list(members)
    if not members:
        raise ConfigError("a run needs at least one member")
    if max_chunks < 0:
        raise ConfigError(f"max_chunks must be >= 0, got {max_chunks}")
    run_dir = Path(run_dir) if run_dir is not None else None
    if resume and run_dir is None:
        raise checkpointing.CheckpointError("resume needs the run folder to continue")
    precision = members[0].matmul_precision
    with contextlib.nullcontext() if precision == "default" else jax.default_matmul_precision(precision):
        program = prepare(members, devices=devices, trainer=trainer, env=env)
        point, state = _start(program, run_dir, resume)
        return _loop(program, state, point, run_dir, progress=progress, log_fn=log_fn, on_chunk=on_chunk,
                     max_chunks=max_chunks, checkpoint=checkpoint, checkpoint_every=checkpoint_every,
                     keep_checkpoints=keep_checkpoints, remove_checkpoints_when_done=remove_checkpoints_when_done,
                     write_outputs=write_outputs, tensorboard=tensorboard, desc=desc)


def _fields(program: Program) -> tuple[str, ...]:
    """The metrics columns: a population's rows say which member they are."""
    return (("member",) if program.population else ()) + (*METRIC_FIELDS, *diagnostic_names(program.members[0]),
                                                          "wall_time")


def _start(program: Program, run_dir: Path | None, resume: bool):
    """The resume point (None for a fresh run) and the state to start from; a fresh run's folder
    must be new or empty. Reads only: nothing is written before the loop starts."""
    point = None
    if resume:
        point = checkpointing.resume_point(run_dir, program.members, program.abstract_state(), versions(),
                                           _fields(program))
    elif run_dir is not None:
        checkpointing.claim_new_run_dir(run_dir)
    if point is not None and point.state is not None:
        return point, jax.device_put(program.pad(point.state), program.state_sharding)
    return point, program.init(program.keys, program.hp)


def _loop(program: Program, state, point, run_dir: Path | None, *, progress, log_fn, on_chunk, max_chunks,
          checkpoint, checkpoint_every, keep_checkpoints, remove_checkpoints_when_done, write_outputs,
          tensorboard, desc) -> RunResult:
    """The chunk loop of ``run`` (its arguments), from ``state`` and the resume ``point``."""
    members, config, population = program.members, program.members[0], program.population
    fields = _fields(program)
    wall_start = time.perf_counter() - (point.wall_time if point is not None else 0.0)
    chunk_fn = program.chunk.lower(state, program.hp).compile()
    compile_s = time.perf_counter() - wall_start - (point.wall_time if point is not None else 0.0)

    history = point.history if point is not None else {k: [] for k in fields}
    rows = len(history.get("env_steps", []))  # a run from before a column existed: nan in its rows
    history = {k: history.get(k, [math.nan] * rows) for k in fields}
    resumes = point.resumes if point is not None else []
    train_s = point.train_s if point is not None else 0.0
    checkpoint = run_dir is not None if checkpoint is None else checkpoint
    every = config.checkpoint_every if checkpoint_every is None else checkpoint_every
    log = store = board = None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        checkpointing.write_run_config(run_dir, members, versions(), resumes,
                                       env_class=type(program.trainer.env_info.raw).__name__)
        if point is not None:
            checkpointing.rewrite_metrics(run_dir / "metrics.csv", history)
        log = MetricsLog(run_dir / "metrics.csv", fields)
        if checkpoint:
            store = checkpointing.Checkpointer(run_dir, keep_checkpoints or config.keep_checkpoints)
        if tensorboard and not population:
            board = tb_logger.for_run(run_dir, config.to_dict(), history, resumed=point is not None)
    last_checkpoint = point.checkpoint if point is not None else None
    nonfinite: list[str | None] = [None] * len(members)

    def save_checkpoint():
        meta = {"config": config.to_dict(), "members": [m.to_dict() for m in members] if population else None,
                "versions": versions(), "metrics": history, "train_s": train_s,
                "wall_time": history["wall_time"][-1] if history["wall_time"] else 0.0, "resumes": resumes}
        saved = store.save(program.unpad(state), meta)
        save_policy(run_dir, program, program.unpad(state))
        return saved

    chunk_steps = config.iterations_per_chunk * config.num_envs
    steps = int(state.env_steps)
    first = steps // chunk_steps
    bar = _progress(config.num_chunks * chunk_steps, progress, desc)
    bar.update(steps)
    done = first
    try:
        for i in range(first, config.num_chunks):
            if max_chunks and i - first >= max_chunks:
                break
            chunk_start = time.perf_counter()
            state, chunk_metrics = jax.block_until_ready(chunk_fn(state, program.hp))
            chunk_s = time.perf_counter() - chunk_start
            train_s += chunk_s
            done = i + 1
            per_member = _member_metrics(chunk_metrics, program)
            wall = time.perf_counter() - wall_start
            for m in range(len(members)):
                row = ({"member": m} if population else {}) | {k: float(v[m]) for k, v in per_member.items()}
                row["wall_time"] = wall
                for k, v in row.items():
                    history[k].append(v)
                if log is not None:
                    log.append(row)
                if board is not None:
                    board.log(row)
                if log_fn is not None:
                    log_fn(row)
            _check_finite(state, program, nonfinite, last_checkpoint)
            previous, steps = steps, int(state.env_steps)
            complete = done == config.num_chunks
            if store is not None and not complete and checkpointing.due(previous, steps, every):
                last_checkpoint = save_checkpoint()
            if on_chunk is not None:
                on_chunk(ChunkReport(i, steps, per_member, chunk_s, train_s, complete, state,
                                     _stack_history(history, len(members), population)))
            bar.set_postfix(eval_return=f"{np.mean(per_member['eval_return']):.1f}", refresh=False)
            bar.update(chunk_steps)
        complete = done == config.num_chunks
        final_wanted = not (complete and remove_checkpoints_when_done)
        if store is not None and done > first and final_wanted and (
                last_checkpoint is None or last_checkpoint.name != str(steps)):
            last_checkpoint = save_checkpoint()
    finally:
        bar.close()
        if log is not None:
            log.close()
        if store is not None:
            store.close()
        if board is not None:
            board.close()
    complete = done == config.num_chunks
    if complete and run_dir is not None:
        if not (run_dir / policy.POLICIES / str(steps)).is_dir():  # a checkpoint there wrote it already
            save_policy(run_dir, program, program.unpad(state))
        if remove_checkpoints_when_done:
            shutil.rmtree(run_dir / checkpointing.CHECKPOINTS, ignore_errors=True)
    result = RunResult(members, program.unpad(state), _stack_history(history, len(members), population), program,
                       run_dir, compile_s, train_s, complete, resumes, nonfinite)
    if run_dir is not None and write_outputs and complete and history["wall_time"]:
        from zospi_jax.analysis import outputs

        result.summary = outputs.write_run_outputs(result)
    return result


def save_policy(run_dir: Path, program: Program, state) -> Path:
    """The policy (or a population's policies) of ``state`` as ``run_dir/policies/<env_steps>/``
    (``zospi_jax.storage.policy``'s format, read back by ``policy.load_policy``)."""
    steps = int(np.asarray(state.env_steps).reshape(-1)[0])
    path = Path(run_dir) / policy.POLICIES / str(steps)
    if program.population:
        return policy.save_population_policies(path, state, program.members[0], versions(),
                                               seeds=[m.seed for m in program.members])
    return policy.save_run_policy(run_dir, state, program.members[0], versions())


def _member_metrics(chunk_metrics: ChunkMetrics, program: Program) -> dict[str, np.ndarray]:
    values = dataclasses.asdict(jax.device_get(chunk_metrics))
    diagnostics = np.asarray(values.pop("diagnostics"))
    values.update({name: diagnostics[..., i] for i, name in enumerate(diagnostic_names(program.members[0]))})
    return {k: np.atleast_1d(np.asarray(v))[:program.size] for k, v in values.items()}


def _check_finite(state, program: Program, nonfinite: list, last_checkpoint) -> None:
    flags = np.atleast_1d(np.asarray(state.nonfinite))[:program.size]
    steps = np.atleast_1d(np.asarray(state.nonfinite_step))[:program.size]
    if not program.population:
        if flags[0]:
            where = (f"last good checkpoint: {last_checkpoint}" if last_checkpoint is not None
                     else "no checkpoint was written before it")
            raise guards.NonFiniteError(f"{guards.message(flags[0], steps[0])}; the run stopped ({where})")
        return
    for m in np.flatnonzero(flags):
        if nonfinite[m] is None:
            nonfinite[m] = guards.message(flags[m], steps[m])
            print(f"zospi: member {m} ({program.members[m].algo}, seed {program.members[m].seed}): "
                  f"{nonfinite[m]}; the other members go on", file=sys.stderr, flush=True)


def _stack_history(history: dict[str, list], size: int, population: bool) -> dict[str, np.ndarray]:
    """The metrics columns as ``[members, evaluations]`` arrays (``wall_time``: ``[evaluations]``)."""
    out = {k: np.asarray(v, float).reshape(-1, size).T for k, v in history.items() if k not in ("member", "wall_time")}
    out["wall_time"] = np.asarray(history["wall_time"], float).reshape(-1, size)[:, 0] if history["wall_time"] \
        else np.zeros(0)
    return out


class MetricsLog:
    """Appends one CSV row per member and evaluation and flushes it immediately."""

    def __init__(self, path: Path, fields: Sequence[str]):
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=list(fields))
        if path.stat().st_size == 0:
            self._writer.writeheader()

    def append(self, row: dict[str, float]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _progress(total: int, enabled: bool, desc: str | None):
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, disable=not enabled, desc=desc,
                dynamic_ncols=True, file=sys.stderr, smoothing=0.3)


def read_history(run_dir: Path) -> dict[str, list]:
    """``metrics.csv`` of a run folder as columns of floats."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


