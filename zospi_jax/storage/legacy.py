"""Policy layouts written before the policy format (``zospi_jax.storage.policy``), read in one place:

* ``params/`` of a run folder beside its ``config.json`` (actor, critics and targets; no
  observation statistics);
* the per-task policies of earlier locomotion runs, ``<task>-<algo>-policy/`` (actor and
  statistics stacked over seeds), with their run file ``<task>-<algo>.json`` (the config and the
  evaluation steps) beside them.

Nothing else in the library knows these layouts. ``policy.read_policy`` checks what this returns
against the config before anything acts with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable


class LegacyLayoutError(ValueError):
    """A folder looks like an old layout but cannot be read as one."""


@dataclass
class OldPolicy:
    actor: Any
    obs_stats: Any
    config: Any
    path: Path
    layout: str
    """``params`` or ``locomotion``."""
    env_steps: int | None
    members: int | None


def read_old_layout(path: Path, *, restore: Callable[[Path, str], dict],
                    read_config: Callable[[Any, Path], Any]) -> OldPolicy | None:
    """The policy of an old layout at ``path``, or None when ``path`` is none of them.

    ``restore(path, what)`` reads an orbax tree and ``read_config(values, where)`` a config, each
    raising the caller's own error for a damaged file."""
    if (path / "params").is_dir() and (path / "config.json").is_file():
        return _params(path, restore)
    if (path / "_CHECKPOINT_METADATA").is_file() and path.name.endswith("-policy"):
        return _per_task(path, restore, read_config)
    return None


def _params(run_dir: Path, restore) -> OldPolicy:
    from zospi_jax.storage.checkpointing import CheckpointError, run_config

    try:
        config = run_config(run_dir)
    except CheckpointError as err:
        raise LegacyLayoutError(str(err)) from None
    tree = restore(run_dir / "params", "parameters")
    return OldPolicy(tree.get("actor"), None, config, run_dir / "params", "params", None, None)


def _per_task(path: Path, restore, read_config) -> OldPolicy:
    run_file = path.with_name(path.name[: -len("-policy")] + ".json")
    if not run_file.is_file():
        raise LegacyLayoutError(f"{str(path)!r} looks like a locomotion run's policies, but its run file "
                                f"{str(run_file)!r} (which holds the config) is missing")
    try:
        result = json.loads(run_file.read_text())
        values = result["config"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise LegacyLayoutError(f"{str(run_file)!r} is not a locomotion run file ({err})") from None
    config = read_config(values, run_file)
    tree = restore(path, "policies")
    actor = tree.get("actor")
    try:
        members = int(actor["params"]["MLP_0"]["Dense_0"]["kernel"].shape[0])
    except (KeyError, TypeError, IndexError):
        members = None
    steps = result.get("steps") or [None]
    return OldPolicy(actor, tree.get("obs_stats"), config, path, "locomotion", steps[-1], members)


def sizes(actor: Any) -> tuple[int | None, int | None]:
    """(observation size, action size) of an old layout's actor: those layouts were all written by
    the deterministic MLP actor (``MLP_0`` of ``Dense_0`` .. ``Dense_n``), and kept no sizes of their
    own. (None, None) for anything else."""
    try:
        mlp = actor["params"]["MLP_0"]
        kernels = [mlp[f"Dense_{i}"]["kernel"] for i in range(len(mlp))]
        return int(kernels[0].shape[-2]), int(kernels[-1].shape[-1])
    except (KeyError, TypeError, IndexError, AttributeError):
        return None, None
