"""Full-state checkpoints and exact resume (docs/checkpoints.md).

A checkpoint is one orbax step folder ``RUN_DIR/checkpoints/<env_steps>/`` with two items:

* ``state``: the whole ``TrainState`` (parameters, targets, optimiser states, the replay
  buffer's contents and pointers, the batched env states, the key, the counters and the
  non-finite flag) saved with ``StandardSave`` as plain numpy arrays (tensorstore/OCDBT);
* ``meta``: JSON with the format version, the resolved config, the library versions, the
  metrics history so far, the elapsed wall time and the record of earlier resumes.

Nothing here unpickles: the state is restored into a freshly built abstract ``TrainState``
(``jax.eval_shape`` of ``init``), so only arrays of the expected shapes and dtypes come back,
and the metadata is JSON. orbax writes each step into a temporary folder and renames it when
complete (``AtomicRenameTemporaryPath``), so a checkpoint is either complete or absent; an
interrupted write leaves a ``*.orbax-checkpoint-tmp-*`` folder that is never read and is
removed when the run is next resumed.

Every check in ``resume_point`` reads only: a refused resume leaves the run folder as it was.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax

from zospi_jax.storage import files
from zospi_jax.config import Config, ConfigError

FORMAT_VERSION = 1
"""Bumped whenever the saved layout changes; newer checkpoints are refused, not guessed at."""
CHECKPOINTS = "checkpoints"
SAFE_FIELDS = ("total_steps", "checkpoint_every", "keep_checkpoints")
"""Config fields a resume may change. Every other field changes shapes, the program or the
random stream (eval_every moves the chunk boundaries, and each chunk draws an evaluation
key), so a run continued with a new value would not be the run that was started."""


DAMAGED = "damaged-checkpoints"
"""Where a checkpoint that could not be read goes once the resumed run writes that step again."""


class CheckpointError(ValueError):
    """A run folder or checkpoint cannot be used as asked; the message says why and where."""


# The values read_only implies, spelled out so that orbax does not warn about each one.
_READ_ONLY = dict(read_only=True, create=False, save_interval_steps=0)


def _manager(directory: Path, **options):
    import orbax.checkpoint as ocp

    with quiet_absl():
        return ocp.CheckpointManager(
            directory, options=ocp.CheckpointManagerOptions(enable_async_checkpointing=False, **options))


@contextlib.contextmanager
def quiet_absl():
    """absl's log lines (orbax's "Given directory is read only" warnings) held back below errors
    while a checkpoint folder is opened: they would print before the one line a refused resume
    gives."""
    import logging

    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(max(level, logging.ERROR))
    try:
        yield
    finally:
        logger.setLevel(level)


class Checkpointer:
    """Writes the checkpoints of one run and keeps the newest ``keep`` of them."""

    def __init__(self, run_dir: Path, keep: int):
        self.directory = Path(run_dir).resolve() / CHECKPOINTS
        self._manager = _manager(self.directory, max_to_keep=keep, create=True, cleanup_tmp_directories=True)

    def save(self, state, meta: dict[str, Any]) -> Path:
        """Saves ``state`` and ``meta`` as step ``state.env_steps``; returns when it is on disk."""
        import orbax.checkpoint as ocp

        step = int(state.env_steps)
        existing = self.directory / str(step)
        if existing.exists():  # a damaged checkpoint that the resume skipped: kept aside, not overwritten
            aside = self.directory.parent / DAMAGED / str(step)
            aside.parent.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(aside, ignore_errors=True)
            existing.rename(aside)
            self._manager.reload()
        self._manager.save(step, force=True, args=ocp.args.Composite(
            state=ocp.args.StandardSave(jax.device_get(state)),
            meta=ocp.args.JsonSave({"format_version": FORMAT_VERSION, **meta}),
        ))
        self._manager.wait_until_finished()
        return self.directory / str(step)

    def close(self) -> None:
        self._manager.close()


def due(previous_steps: int, steps: int, every: int) -> bool:
    """Whether a periodic checkpoint falls in (previous_steps, steps]: chunks end where they
    end, so a checkpoint is taken at the first chunk end at or after each multiple of every."""
    return every > 0 and steps // every > previous_steps // every


def latest_step(run_dir: Path) -> int | None:
    """The newest complete checkpoint of ``run_dir`` (None if there is none); reads only."""
    steps = all_steps(run_dir)
    return steps[-1] if steps else None


def all_steps(run_dir: Path) -> list[int]:
    """The complete checkpoints of ``run_dir``, oldest first; reads only."""
    directory = Path(run_dir).resolve() / CHECKPOINTS
    if not directory.is_dir():
        return []
    with quiet_absl():
        return sorted(_manager(directory, **_READ_ONLY).all_steps())


def load(run_dir: Path, abstract_state, step: int | None = None):
    """Reads checkpoint ``step`` (default: the newest) into the structure of ``abstract_state``.

    Returns:
        ``(state, meta)``: a ``TrainState`` of numpy arrays and the metadata dict.

    Raises:
        CheckpointError: no checkpoint, unreadable or truncated files, a newer format version,
            or arrays that do not fit ``abstract_state``.
    """
    import orbax.checkpoint as ocp

    directory = Path(run_dir).resolve() / CHECKPOINTS
    step = latest_step(run_dir) if step is None else step
    if step is None:
        raise CheckpointError(f"{str(directory)!r} holds no complete checkpoint")
    path = directory / str(step)
    _silence_closed_loop_callbacks()
    manager = _manager(directory, **_READ_ONLY)
    try:
        with quiet_absl():
            meta = manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as err:  # orbax raises many types for damaged files; all mean "unreadable"
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read ({_first_line(err)})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("format_version"), int):
        raise CheckpointError(f"checkpoint {str(path)!r} has no format version: not a zospi-jax checkpoint")
    if meta["format_version"] > FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {str(path)!r} has format version {meta['format_version']}, newer than the "
            f"{FORMAT_VERSION} this zospi-jax reads; resume it with the zospi-jax that wrote it")
    try:
        with quiet_absl():
            state = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract_state)))["state"]
    except Exception as err:  # see above
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read ({_first_line(err)})") from None
    return state, meta


def _silence_closed_loop_callbacks() -> None:
    """When a restore fails on damaged files, orbax closes its event loop while tensorstore
    still holds callbacks into it; each then ends as an unraisable "Event loop is closed"
    RuntimeError that Python prints as a traceback. The failure itself is reported as a
    ``CheckpointError``, so exactly those are dropped; anything else goes to the old hook."""
    previous = sys.unraisablehook
    if getattr(previous, "_zospi_filter", False):
        return

    def hook(unraisable):
        err = unraisable.exc_value
        if not (isinstance(err, RuntimeError) and str(err) == "Event loop is closed"):
            previous(unraisable)

    hook._zospi_filter = True
    sys.unraisablehook = hook


def _first_line(err: Exception) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text.splitlines()[0][:200]}" if text else type(err).__name__


# --- run folders -----------------------------------------------------------------------------
def run_config(run_dir: Path) -> Config:
    """The resolved config saved in ``run_dir/config.json`` (a population's first member);
    refuses anything that is not a run."""
    return run_members(run_dir)[0]


def run_members(run_dir: Path) -> list[Config]:
    """Every member's config saved in ``run_dir/config.json`` (one for a single run)."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise CheckpointError(f"run folder {str(run_dir)!r} does not exist")
    if not run_dir.is_dir():
        raise CheckpointError(f"{str(run_dir)!r} is not a folder")
    path = run_dir / "config.json"
    if not path.is_file():
        raise CheckpointError(f"{str(run_dir)!r} is not a zospi run folder (no config.json)")
    try:
        saved = json.loads(path.read_text())
        values = saved.get("members") or [saved["config"]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError, KeyError, AttributeError) as err:
        raise CheckpointError(f"{str(path)!r} is not a zospi run config ({_first_line(err)})") from None
    try:
        return [Config.from_dict(v, drop_foreign=True) for v in values]
    except ConfigError as err:
        raise CheckpointError(f"{str(path)!r}: {err}") from None


def claim_new_run_dir(run_dir: Path) -> None:
    """Refuses to start a new run in a folder that already holds files."""
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise CheckpointError(
            f"run folder {str(run_dir)!r} already exists and is not empty; resume it "
            "(resume_from / --resume), choose another folder, or pass --overwrite")


def write_run_config(run_dir: Path, members: Config | list[Config], versions: dict, resumes: list,
                     env_class: str | None = None, env: dict | None = None) -> None:
    """Writes ``config.json`` atomically: the config (a population's first member), the env's
    class name and what the env object is (``envs.describe_env``: class, import path, backend,
    which for an env object passed in may differ from the config's ``backend``), the plug-ins
    its algorithm and env came from (``plugins.for_config``), every member's config when there
    are several, the versions and the resume record."""
    from zospi_jax import plugins

    members = [members] if isinstance(members, Config) else list(members)
    record = {"config": members[0].to_dict(), "env_class": env_class, "env": env,
              "plugins": plugins.for_config(members[0]), "versions": versions, "resumes": resumes}
    if len(members) > 1:
        record["members"] = [m.to_dict() for m in members]
    files.write_json(run_dir / "config.json", record)


def rewrite_metrics(path: Path, history: dict[str, list[float]]) -> None:
    """Replaces ``metrics.csv`` by the checkpoint's rows: rows logged after the checkpoint, by
    the run that was stopped, are dropped and come again, identical, from the resumed run."""
    with files.written(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history))
        writer.writeheader()
        for values in zip(*history.values()):
            writer.writerow(dict(zip(history, values)))


# --- resume --------------------------------------------------------------------------------------
def config_changes(saved: Config, config: Config) -> tuple[list[str], dict[str, list]]:
    """Splits the fields that differ into refused ones and allowed ones ``{field: [old, new]}``."""
    changed = {f.name: [getattr(saved, f.name), getattr(config, f.name)] for f in dataclasses.fields(Config)
               if getattr(saved, f.name) != getattr(config, f.name)}
    refused = sorted(n for n in changed if n not in SAFE_FIELDS)
    if saved.replay_capacity != config.replay_capacity and "buffer_size" not in refused:
        # buffer_size=0 sizes the replay from total_steps, so total_steps then fixes a shape.
        refused.append("total_steps (it sets the replay capacity while buffer_size is 0)")
    allowed = {n: [_plain(v) for v in pair] for n, pair in changed.items() if n in SAFE_FIELDS}
    return refused, allowed


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


@dataclass
class ResumePoint:
    """Where a resumed run starts: its state (None: no checkpoint yet, start from the
    beginning), the metrics so far, the elapsed wall time and the resume record."""

    state: Any
    history: dict[str, list[float]]
    wall_time: float
    resumes: list[dict]
    checkpoint: Path | None
    train_s: float = 0.0
    """Seconds spent in training chunks before this point (wall time less compiles and saves)."""


def no_checkpoint_error(run_dir: Path) -> CheckpointError:
    """The error of a resume that finds no checkpoint in ``run_dir``."""
    directory = Path(run_dir).resolve() / CHECKPOINTS
    where = "is missing" if not directory.is_dir() else "holds no complete checkpoint"
    return CheckpointError(f"nothing to resume: {str(directory)!r} {where}; to train {str(run_dir)!r}'s config "
                           "from step 0 instead, start it over explicitly (zospi train --resume RUN_DIR "
                           "--start-over; driver.run(..., start_over=True))")


def resume_point(run_dir: Path, members: Config | list[Config], abstract_state, versions: dict,
                 metric_fields: tuple[str, ...], *, start_over: bool = False,
                 say=lambda line: print(line, file=sys.stderr)) -> ResumePoint:
    """Checks that ``members`` may continue ``run_dir`` and loads its newest checkpoint.

    Args:
        run_dir: the run folder to continue.
        members: the config (or a population's configs) to continue with; each may differ
            from the saved one only in ``SAFE_FIELDS``.
        abstract_state: ``jax.eval_shape`` of the state the checkpoint must fit.
        versions: this process's library versions, recorded with the resume.
        metric_fields: the metrics columns (a fresh history when there is no checkpoint).
        start_over: a folder with no checkpoint (its config checked) starts from step 0
            instead of raising.
        say: where the one line goes that a skipped damaged checkpoint gets.

    The newest checkpoint that cannot be read (a file cut short by a kill, say) is skipped for
    the one before it, with one line through ``say``; only when none can be read is it an error.

    Raises:
        CheckpointError: the folder is not a run, it holds no checkpoint (unless ``start_over``),
            no checkpoint can be read or one is from a newer format, the members differ in number
            or in a refused field, or total_steps is below the checkpoint's step.
    """
    members = [members] if isinstance(members, Config) else list(members)
    saved = run_members(run_dir)
    steps = all_steps(run_dir)
    directory = Path(run_dir).resolve() / CHECKPOINTS
    if not steps:
        _check_all(run_dir, saved, members)
        if not start_over:
            raise no_checkpoint_error(run_dir)
        return ResumePoint(None, {k: [] for k in metric_fields}, 0.0, [], None)
    failures: list[CheckpointError] = []
    for step in reversed(steps):
        try:
            state, meta = load(run_dir, abstract_state, step)
            break
        except CheckpointError as err:
            if "newer than" in str(err):
                raise
            failures.append(err)
    else:
        raise CheckpointError(str(failures[0]) + (f"; the {len(failures) - 1} before it cannot be read either"
                                                  if len(failures) > 1 else ""))
    if failures:
        before = "the one before it" if len(failures) == 1 else f"the newest readable one ({len(failures)} skipped)"
        say(f"zospi: {failures[0]}; resuming from {before} ({step} env steps); what cannot be read moves to "
            f"{DAMAGED}/ when the run writes its step again")
    path = directory / str(step)
    try:
        saved = [Config.from_dict(v, drop_foreign=True) for v in (meta.get("members") or [meta["config"]])]
    except (ConfigError, KeyError, TypeError) as err:
        raise CheckpointError(f"checkpoint {str(path)!r} holds no valid config ({err})") from None
    allowed = _check_all(run_dir, saved, members)
    if members[0].total_steps < step:
        raise CheckpointError(
            f"total_steps ({members[0].total_steps}) is below the checkpoint's {step} env steps in {str(path)!r}")
    versions_changed = {k: [v, versions.get(k)] for k, v in meta.get("versions", {}).items() if versions.get(k) != v}
    record = {"at_env_steps": step, "changed": allowed, "versions_changed": versions_changed}
    return ResumePoint(state, meta["metrics"], float(meta["wall_time"]), [*meta.get("resumes", []), record], path,
                       float(meta.get("train_s", 0.0)))


def _check_all(run_dir: Path, saved: list[Config], members: list[Config]) -> dict[str, list]:
    if len(saved) != len(members):
        raise CheckpointError(f"cannot resume {str(run_dir)!r}: it holds {len(saved)} member(s), "
                              f"not {len(members)}")
    allowed: dict[str, list] = {}
    for old, new in zip(saved, members):
        allowed |= _check_changes(run_dir, old, new)
    return allowed


def _check_changes(run_dir: Path, saved: Config, config: Config) -> dict[str, list]:
    refused, allowed = config_changes(saved, config)
    if refused:
        raise CheckpointError(
            f"cannot resume {str(run_dir)!r} with a different {', '.join(refused)}: these change shapes or "
            f"results (only {', '.join(SAFE_FIELDS)} may change)")
    return allowed
