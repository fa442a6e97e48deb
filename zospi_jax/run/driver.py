"""The run driver: the one chunked training loop behind every entry point.

``run(members, options)`` trains one or more members (configs that share every static field)
chunk by chunk: ``config.eval_every`` env steps of the jitted ``train_chunk`` (collect, learn,
then one greedy evaluation), then back to Python. ``options`` is one ``RunOptions`` (or its fields
as keywords). Between chunks, and only there, it calls its per-chunk pieces in turn (``_pieces``):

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

Members: ``prepare`` is the one place where a single run and a population differ: it compiles
them differently and gives the program its ``MemberRules`` (the member column, TensorBoard, what
a non-finite member does), which the pieces read. One member is compiled as the plain
``jit(train_chunk)`` on one device, so that a run of one costs what it costs alone. Several are ``jit(vmap(train_chunk))`` with the step counters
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
from zospi_jax.config import Config, ConfigError, check_budget
from zospi_jax.envs import describe_env
from zospi_jax.run.members import check_static, stack_inputs
from zospi_jax.storage.provenance import versions
from zospi_jax.trainer import ChunkMetrics, Trainer, TrainState, make_trainer, population_axes

METRIC_FIELDS = tuple(f.name for f in dataclasses.fields(ChunkMetrics) if f.name != "diagnostics")
"""The metrics every run reports; the algorithm's diagnostics follow them (``diagnostic_names``)."""


def diagnostic_names(config: Config) -> tuple[str, ...]:
    """The diagnostics columns of ``config``'s runs (``Algorithm.diagnostics``; none when off)."""
    return config.algorithm.diagnostics if config.diagnostics else ()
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
    rules: "MemberRules" = None
    """What a single run and a population do differently between chunks (``prepare`` sets it)."""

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
            trainer: Trainer | None = None, env: Any = None, abstract: bool = False) -> Program:
    """Builds the members' program without compiling or running it.

    Args:
        members: configs that share every static field (seeds and traced fields may differ).
        devices: the devices to shard a population over (default: all local devices).
        trainer: a trainer built for ``members[0]`` (default: ``make_trainer(members[0], env)``).
        env: a brax ``Env`` object to train on instead of the registered ``config.env``.
        abstract: the keys and hyper-parameters as ``jax.ShapeDtypeStruct``s carrying their
            shardings instead of arrays placed there, so that the program compiles for devices
            this process cannot run on (the compile-only devices of a TPU topology,
            ``zospi_jax.run.tpu``).

    Raises:
        ConfigError: no member, or members differing in a static field.
    """
    members = list(members)
    check_static(members)
    devices = list(devices or jax.local_devices())

    def place(tree, sharding):
        if abstract:
            return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)
        return jax.device_put(tree, sharding)

    trainer = trainer or make_trainer(members[0], env)
    keys, hp = stack_inputs(members)
    if len(members) == 1:
        keys, hp = place((keys[0], jax.tree.map(lambda x: x[0], hp)), jax.sharding.SingleDeviceSharding(devices[0]))
        return Program(trainer, members, hp, keys, jax.jit(trainer.init), jax.jit(trainer.train_chunk, donate_argnums=0),
                       False, 1, devices[:1], None, jax.sharding.SingleDeviceSharding(devices[0]), SINGLE)
    used = devices[:min(len(members), len(devices))]
    padded = math.ceil(len(members) / len(used)) * len(used)
    keys, hp = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[:1], padded - len(members), axis=0)]),
                            (keys, hp))
    mesh = Mesh(np.asarray(used), (POPULATION_AXIS,))
    per_member = NamedSharding(mesh, PartitionSpec(POPULATION_AXIS))
    shared = NamedSharding(mesh, PartitionSpec())
    keys, hp = place((keys, hp), per_member)
    axes = population_axes(jax.eval_shape(jax.vmap(trainer.init), keys, hp))
    state_sharding = jax.tree.map(lambda a: shared if a is None else per_member, axes,
                                  is_leaf=lambda a: a is None)
    init = jax.jit(jax.vmap(trainer.init, out_axes=axes), out_shardings=state_sharding)
    chunk = jax.jit(jax.vmap(trainer.train_chunk, in_axes=(axes, 0), out_axes=(axes, 0)),
                    out_shardings=(state_sharding, per_member), donate_argnums=0)
    return Program(trainer, members, hp, keys, init, chunk, True, padded, used, axes, state_sharding, POPULATION)


def check_program(program: Program) -> None:
    """Traces the initial state and one chunk (and so every kind of update in it) abstractly,
    with ``jax.eval_shape``: a shape or type error anywhere in the program, an algorithm's own
    code included, becomes one ``ConfigError`` naming the algorithm and the line it came from,
    before anything compiles or is written. It traces only (no compile): the chunk is traced again
    when it is compiled."""
    import traceback

    config = program.members[0]
    try:
        state = jax.eval_shape(program.init, program.keys, program.hp)
        jax.eval_shape(program.chunk, state, program.hp)
    except ConfigError:
        raise
    except Exception as err:  # any error of tracing: the algorithm's code, an env's, a shape
        frames = [f for f in traceback.extract_tb(err.__traceback__)
                  if "site-packages" not in f.filename and "/jax/" not in f.filename]
        where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno}, in {frames[-1].name})" if frames else ""
        text = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ConfigError(f"algo {config.algo} on env {config.env}: the training program does not trace{where}: "
                          f"{type(err).__name__}: {text[:300]}") from err
    _check_policy_params(config, state)


def _check_policy_params(config: Config, state) -> None:
    """What a saved policy will keep (the algorithm's ``policy_params`` of the actor's parameters)
    is traced too, so that a run whose policy could not be saved stops before it trains."""
    algorithm = config.algorithm
    try:
        kept = jax.eval_shape(algorithm.policy_params, state.actor_params)
    except Exception as err:
        raise ConfigError(f"algo {config.algo}: policy_params fails on the actor's parameters, so no policy could "
                          f"be saved: {type(err).__name__}: {str(err).strip()[:300]}") from err
    leaves = jax.tree.leaves(kept)
    if not leaves or not all(isinstance(x, jax.ShapeDtypeStruct) for x in leaves):
        raise ConfigError(f"algo {config.algo}: policy_params must return a non-empty tree of the actor's arrays, "
                          f"got {type(kept).__name__}")


@dataclass(frozen=True)
class MemberRules:
    """Everything a single run and a population do differently around the compiled chunk (which
    ``prepare`` compiles as ``jit`` or as a sharded ``jit(vmap)``)."""

    member_column: bool
    """Metrics rows say which member they are."""
    tensorboard: bool
    """TensorBoard events (one run's curves; a population's rows are in ``metrics.csv``)."""
    stop_when_nonfinite: bool
    """Stop the run when it goes non-finite (a population records the member and goes on)."""


SINGLE = MemberRules(member_column=False, tensorboard=True, stop_when_nonfinite=True)
POPULATION = MemberRules(member_column=True, tensorboard=False, stop_when_nonfinite=False)


# --- options ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunOptions:
    """What ``run`` does around the training: where it writes, what it reports, when it stops.
    ``run(members, options, **changes)`` takes these as one object, as keywords, or both."""

    run_dir: str | Path | None = None
    """The run folder: a new or empty folder (created if missing) or, with ``resume``, a run
    folder to continue. None: nothing is written."""
    resume: bool = False
    """Continue ``run_dir`` from its newest readable checkpoint; the members may differ from the
    saved ones only in ``checkpointing.SAFE_FIELDS``. A folder with no checkpoint is an error
    unless ``start_over``."""
    start_over: bool = False
    """With ``resume``: a run folder that holds no checkpoint yet trains its (checked) config
    from step 0 instead of raising ``CheckpointError``."""
    progress: bool = True
    """One progress bar on stderr."""
    log_fn: Callable[[dict], None] | None = None
    """Called with every metrics row (one per member and chunk; a population's rows carry ``member``)."""
    on_chunk: Callable[["ChunkReport"], None] | None = None
    """Called with a ``ChunkReport`` after every chunk."""
    max_chunks: int = 0
    """Stop after this many chunks of this call (0: run to the end); a later ``resume`` goes on
    from the last checkpoint."""
    checkpoint: bool | None = None
    """Write full-state checkpoints (default: whenever there is a run folder)."""
    checkpoint_every: int | None = None
    """Env steps between checkpoints (default ``config.checkpoint_every``; 0: only at the end of the call)."""
    keep_checkpoints: int | None = None
    """How many to keep (default ``config.keep_checkpoints``)."""
    remove_checkpoints_when_done: bool = False
    """Delete the checkpoints once the run is complete (a run that will not be continued need not
    keep its replay buffer on disk)."""
    write_outputs: bool = True
    """At the end, write the saved policy, figures and ``summary.json``."""
    tensorboard: bool = True
    """With a run folder, also write TensorBoard event files into it (one run)."""
    devices: Sequence[jax.Device] | None = None
    """Devices to shard a population over."""
    trainer: Trainer | None = None
    """A trainer for ``members[0]`` (default: built from it)."""
    env: Any = None
    """A brax ``Env`` object to train on (``config.env`` is then only a label, recorded in
    ``config.json`` with the env's class name)."""
    desc: str | None = None
    """The progress bar's label."""
    on_ready: Callable[[Program], None] | None = None
    """Called once the program is built and traced and the resume point read, before anything
    compiles or is written (the CLI announces the run there)."""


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
    history: dict[str, np.ndarray] | None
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
def run(members: Sequence[Config], options: RunOptions | None = None, **changes) -> RunResult:
    """Trains ``members`` chunk by chunk (see the module docstring).

    Args:
        members: one config, or several sharing every static field (a population).
        options: a ``RunOptions`` (default: its defaults).
        **changes: ``RunOptions`` fields set on top of ``options``.

    Raises:
        checkpointing.CheckpointError: ``run_dir`` holds another run, or the resume is refused
            (nothing was written).
        guards.NonFiniteError: a single run went non-finite (the message names what, when, and
            the last good checkpoint).
    """
    try:
        options = dataclasses.replace(options or RunOptions(), **changes)
    except TypeError as err:
        raise ConfigError(f"driver.run: {err}") from None
    members = list(members)
    if not members:
        raise ConfigError("a run needs at least one member")
    check_budget(members[0])  # members share total_steps, eval_every, num_envs and start_steps
    if options.max_chunks < 0:
        raise ConfigError(f"max_chunks must be >= 0, got {options.max_chunks}")
    run_dir = Path(options.run_dir) if options.run_dir is not None else None
    if options.resume and run_dir is None:
        raise checkpointing.CheckpointError("resume needs the run folder to continue")
    precision = members[0].matmul_precision
    with contextlib.nullcontext() if precision == "default" else jax.default_matmul_precision(precision):
        program = prepare(members, devices=options.devices, trainer=options.trainer, env=options.env)
        check_program(program)
        point, state = _start(program, run_dir, options.resume, options.start_over)
        if options.on_ready is not None:
            options.on_ready(program)
        return _loop(program, state, point, run_dir, options)


def _fields(program: Program) -> tuple[str, ...]:
    """The metrics columns: a population's rows say which member they are."""
    return (("member",) if program.rules.member_column else ()) + (
        *METRIC_FIELDS, *diagnostic_names(program.members[0]), "wall_time")


def _start(program: Program, run_dir: Path | None, resume: bool, start_over: bool = False):
    """The resume point (None for a fresh run) and the state to start from; a fresh run's folder
    must be new or empty. Reads only: nothing is written before the loop starts."""
    point = None
    if resume:
        point = checkpointing.resume_point(run_dir, program.members, program.abstract_state(), versions(),
                                           _fields(program), start_over=start_over)
    elif run_dir is not None:
        checkpointing.claim_new_run_dir(run_dir)
    if point is not None and point.state is not None:
        return point, jax.device_put(program.pad(point.state), program.state_sharding)
    return point, program.init(program.keys, program.hp)


@dataclass
class _Run:
    """What the loop and its per-chunk pieces share: the state and the record so far."""

    program: Program
    options: RunOptions
    run_dir: Path | None
    state: Any
    history: dict[str, list]
    resumes: list
    train_s: float
    steps: int
    last_checkpoint: Path | None
    nonfinite: list
    done: int = 0


class _Piece:
    """One thing the driver does between chunks; the loop calls every piece in turn."""

    def rows(self, run: _Run, rows: list[dict]) -> None:
        """The chunk's metrics rows (one per member)."""

    def after_chunk(self, run: _Run, report: ChunkReport, previous_steps: int) -> None:
        """After the rows: the chunk as a whole."""

    def finish(self, run: _Run, first: int) -> None:
        """After the last chunk of this call (not after an error)."""

    def close(self) -> None:
        """Always, last."""


class _MetricsCsv(_Piece):
    """``metrics.csv``: one row per member and evaluation, flushed at once (rewritten to the
    checkpoint's rows on a resume)."""

    def __init__(self, run: _Run, fields, resumed: bool):
        if resumed:
            checkpointing.rewrite_metrics(run.run_dir / "metrics.csv", run.history)
        self.log = MetricsLog(run.run_dir / "metrics.csv", fields)

    def rows(self, run, rows):
        for row in rows:
            self.log.append(row)

    def close(self):
        self.log.close()


class _TensorBoard(_Piece):
    def __init__(self, run: _Run, resumed: bool):
        self.board = tb_logger.for_run(run.run_dir, run.program.members[0].to_dict(), run.history, resumed=resumed)

    def rows(self, run, rows):
        for row in rows:
            self.board.log(row)

    def close(self):
        self.board.close()


class _LogFn(_Piece):
    def __init__(self, fn):
        self.fn = fn

    def rows(self, run, rows):
        for row in rows:
            self.fn(row)


class _NonFiniteGuard(_Piece):
    """A single run that went non-finite stops (naming the last good checkpoint); a population
    records the member and goes on."""

    def after_chunk(self, run, report, previous_steps):
        _check_finite(run.state, run.program, run.nonfinite, run.last_checkpoint)


class _Checkpoints(_Piece):
    """Full-state checkpoints every ``checkpoint_every`` env steps and at the end of the call, each
    with its saved policy."""

    def __init__(self, run: _Run):
        config = run.program.members[0]
        self.store = checkpointing.Checkpointer(run.run_dir, run.options.keep_checkpoints or config.keep_checkpoints)
        self.every = config.checkpoint_every if run.options.checkpoint_every is None else run.options.checkpoint_every

    def save(self, run: _Run) -> Path:
        program, history = run.program, run.history
        meta = {"config": program.members[0].to_dict(),
                "members": [m.to_dict() for m in program.members] if program.population else None,
                "versions": versions(), "metrics": history, "train_s": run.train_s,
                "wall_time": history["wall_time"][-1] if history["wall_time"] else 0.0, "resumes": run.resumes}
        saved = self.store.save(program.unpad(run.state), meta)
        save_policy(run.run_dir, program, program.unpad(run.state))
        return saved

    def after_chunk(self, run, report, previous_steps):
        if not report.complete and checkpointing.due(previous_steps, run.steps, self.every):
            run.last_checkpoint = self.save(run)

    def finish(self, run, first):
        complete = run.done == run.program.members[0].num_chunks
        final_wanted = not (complete and run.options.remove_checkpoints_when_done)
        if run.done > first and final_wanted and (
                run.last_checkpoint is None or run.last_checkpoint.name != str(run.steps)):
            run.last_checkpoint = self.save(run)

    def close(self):
        self.store.close()


class _OnChunk(_Piece):
    def __init__(self, fn):
        self.fn = fn

    def after_chunk(self, run, report, previous_steps):
        report.history = _stack_history(run.history, run.program.size, run.program.population)
        self.fn(report)


class _Progress(_Piece):
    def __init__(self, run: _Run):
        config = run.program.members[0]
        self.chunk_steps = config.iterations_per_chunk * config.num_envs
        self.bar = _progress(config.num_chunks * self.chunk_steps, run.options.progress, run.options.desc)
        self.bar.update(run.steps)

    def after_chunk(self, run, report, previous_steps):
        self.bar.set_postfix(eval_return=f"{np.mean(report.metrics['eval_return']):.1f}", refresh=False)
        self.bar.update(self.chunk_steps)

    def close(self):
        self.bar.close()


def _pieces(run: _Run, fields, resumed: bool) -> list[_Piece]:
    """The per-chunk pieces of this run, in the order they are called."""
    options, rules = run.options, run.program.rules
    pieces: list[_Piece] = []
    if run.run_dir is not None:
        pieces.append(_MetricsCsv(run, fields, resumed))
        if options.tensorboard and rules.tensorboard:
            pieces.append(_TensorBoard(run, resumed))
    if options.log_fn is not None:
        pieces.append(_LogFn(options.log_fn))
    pieces.append(_NonFiniteGuard())
    if run.run_dir is not None and (options.checkpoint is None or options.checkpoint):
        pieces.append(_Checkpoints(run))
    if options.on_chunk is not None:
        pieces.append(_OnChunk(options.on_chunk))
    pieces.append(_Progress(run))
    return pieces


def _loop(program: Program, state, point, run_dir: Path | None, options: RunOptions) -> RunResult:
    """The chunk loop of ``run``, from ``state`` and the resume ``point``: the compiled chunk, then
    every per-chunk piece in turn."""
    members, config = program.members, program.members[0]
    fields = _fields(program)
    wall_start = time.perf_counter() - (point.wall_time if point is not None else 0.0)
    chunk_fn = program.chunk.lower(state, program.hp).compile()
    compile_s = time.perf_counter() - wall_start - (point.wall_time if point is not None else 0.0)

    history = point.history if point is not None else {k: [] for k in fields}
    rows = len(history.get("env_steps", []))  # a run from before a column existed: nan in its rows
    history = {k: history.get(k, [math.nan] * rows) for k in fields}
    run = _Run(program, options, run_dir, state, history, point.resumes if point is not None else [],
               point.train_s if point is not None else 0.0, int(state.env_steps),
               point.checkpoint if point is not None else None, [None] * len(members))
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        checkpointing.write_run_config(run_dir, members, versions(), run.resumes,
                                       env_class=type(program.trainer.env_info.raw).__name__,
                                       env=describe_env(program.trainer.env_info.raw))
    first = run.steps // (config.iterations_per_chunk * config.num_envs)
    run.done = first
    pieces: list[_Piece] = []
    try:
        try:
            _chunks(run, program, chunk_fn, fields, first, point, options, pieces, wall_start)
        finally:
            for piece in pieces:
                piece.close()
        return _finish(run, program, run_dir, options, compile_s)
    except OSError as err:  # a write into the run folder failed: no space, no permission, ...
        raise RunWriteError(
            f"a write into {str(run_dir)!r} failed after {run.steps} env steps "
            f"({err.strerror or err}{': ' + str(err.filename) if err.filename else ''}); the run stopped there. "
            + (f"Its newest good checkpoint is {str(run.last_checkpoint)!r}: free the space or fix the "
               f"permissions, then resume it (zospi train --resume {run_dir})" if run.last_checkpoint else
               "It has no checkpoint yet")) from err


class RunWriteError(RuntimeError):
    """A write into the run folder failed (the disk is full, a permission is missing); the run
    stopped, and its newest good checkpoint is named in the message."""


def _chunks(run: _Run, program: Program, chunk_fn, fields, first: int, point, options: RunOptions,
            pieces: list[_Piece], wall_start: float) -> None:
    """The chunks from ``first`` on, and after each the pieces (which ``pieces`` receives, so
    that the caller closes them whatever happens)."""
    members, config = program.members, program.members[0]
    pieces.extend(_pieces(run, fields, resumed=point is not None))
    for i in range(first, config.num_chunks):
        if options.max_chunks and i - first >= options.max_chunks:
            break
        chunk_start = time.perf_counter()
        run.state, chunk_metrics = jax.block_until_ready(chunk_fn(run.state, program.hp))
        chunk_s = time.perf_counter() - chunk_start
        run.train_s += chunk_s
        run.done = i + 1
        per_member = _member_metrics(chunk_metrics, program)
        wall = time.perf_counter() - wall_start
        chunk_rows = []
        for m in range(len(members)):
            row = ({"member": m} if program.rules.member_column else {}) | {k: float(v[m])
                                                                             for k, v in per_member.items()}
            row["wall_time"] = wall
            for k, v in row.items():
                run.history[k].append(v)
            chunk_rows.append(row)
        for piece in pieces:
            piece.rows(run, chunk_rows)
        previous, run.steps = run.steps, int(run.state.env_steps)
        report = ChunkReport(i, run.steps, per_member, chunk_s, run.train_s, run.done == config.num_chunks,
                             run.state, None)
        for piece in pieces:
            piece.after_chunk(run, report, previous)
    for piece in pieces:
        piece.finish(run, first)


def _finish(run: _Run, program: Program, run_dir: Path | None, options: RunOptions, compile_s: float) -> RunResult:
    """After the chunks: the final policy, the result, and the run's outputs."""
    members, config = program.members, program.members[0]
    complete = run.done == config.num_chunks
    if complete and run_dir is not None:
        if not (run_dir / policy.POLICIES / str(run.steps)).is_dir():  # a checkpoint there wrote it already
            save_policy(run_dir, program, program.unpad(run.state))
        if options.remove_checkpoints_when_done:
            shutil.rmtree(run_dir / checkpointing.CHECKPOINTS, ignore_errors=True)
    result = RunResult(members, program.unpad(run.state), _stack_history(run.history, len(members), program.population),
                       program, run_dir, compile_s, run.train_s, complete, run.resumes, run.nonfinite)
    if run_dir is not None and options.write_outputs and complete and run.history["wall_time"]:
        from zospi_jax.analysis import outputs

        result.summary = outputs.write_run_outputs(result)
    return result


def save_policy(run_dir: Path, program: Program, state) -> Path:
    """The policy (or a population's policies) of ``state`` as ``run_dir/policies/<env_steps>/``
    (``zospi_jax.storage.policy``'s format, read back by ``policy.load_policy``)."""
    steps = int(np.asarray(state.env_steps).reshape(-1)[0])
    path = Path(run_dir) / policy.POLICIES / str(steps)
    env_info = program.trainer.env_info
    sizes = dict(observation_size=env_info.observation_size, action_size=env_info.action_size,
                 action_low=env_info.action_low, action_high=env_info.action_high,  # the box the actor squashes into
                 extra={"env": describe_env(env_info.raw)})  # eval rebuilds an env object from its import path
    if program.population:
        return policy.save_population_policies(path, state, program.members[0], versions(),
                                               seeds=[m.seed for m in program.members], **sizes)
    return policy.save_run_policy(run_dir, state, program.members[0], versions(), **sizes)


def _member_metrics(chunk_metrics: ChunkMetrics, program: Program) -> dict[str, np.ndarray]:
    values = dataclasses.asdict(jax.device_get(chunk_metrics))
    diagnostics = np.asarray(values.pop("diagnostics"))
    values.update({name: diagnostics[..., i] for i, name in enumerate(diagnostic_names(program.members[0]))})
    return {k: np.atleast_1d(np.asarray(v))[:program.size] for k, v in values.items()}


def _check_finite(state, program: Program, nonfinite: list, last_checkpoint) -> None:
    flags = np.atleast_1d(np.asarray(state.nonfinite))[:program.size]
    steps = np.atleast_1d(np.asarray(state.nonfinite_step))[:program.size]
    if program.rules.stop_when_nonfinite:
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
