"""Saved policies: the one format every saver writes, and ``load_policy`` that reads it back.

A policy folder holds what acting needs and nothing else:

* ``policy.json``: the format name and version, the resolved config, the library versions,
  the env step it was taken at, the observation and action sizes, the action box, and
  ``members`` (null for one agent, the size of the leading member axis for a population);
* ``params/``: ``{"actor": actor parameters, "obs_stats": {"count", "mean", "m2"}}`` as plain
  arrays (orbax ``StandardSave``; a population's leaves carry a leading member axis).

A run folder of ``runner.train`` holds one policy per checkpoint in ``policies/<env_steps>/``
(the newest is the final one). ``load_policy`` also reads a run's full-state checkpoints
``checkpoints/<step>/`` (``zospi_jax.storage.checkpointing``), and the layouts written before this format
through ``zospi_jax.storage.legacy``.

Nothing is unpickled: arrays are read as orbax saved them and checked against the shapes the
config implies before they are used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from zospi_jax.storage import files, legacy
from zospi_jax.config import Config, ConfigError
from zospi_jax.core.networks import Params
from zospi_jax.core.normalization import RunningStats, normalize
from zospi_jax.envs.registry import action_bound

FORMAT = "zospi-policy"
FORMAT_VERSION = 1
POLICIES = "policies"
POLICY_FILE = "policy.json"


class PolicyError(ValueError):
    """A folder holds no policy that can be used as asked; the message says why and where."""


@dataclass
class SavedPolicy:
    """A policy read back: arrays (numpy), its config and where it came from."""

    actor_params: Params
    obs_stats: RunningStats | None
    """None where the folder kept no statistics (only accepted when ``normalize_obs`` is off)."""
    config: Config
    env_steps: int | None
    members: int | None
    """Size of the member axis of ``actor_params`` (None: one agent, or one member selected)."""
    observation_size: int
    action_size: int
    action_low: float | tuple[float, ...]
    """The action box the actor squashes into: one float, or one per action dimension."""
    action_high: float | tuple[float, ...]
    path: Path
    layout: str
    """``policy``, ``params``, ``checkpoint`` or ``locomotion``: the layout it was read from."""
    env: dict | None = None
    """What the run's env object was (``envs.describe_env``: its class and import path), where
    the policy file records it: ``zospi eval`` and ``render`` rebuild an env object that was
    passed to ``train(env=...)`` from its import path."""

    def act_fn(self) -> Callable[[jax.Array], jax.Array]:
        """The jitted greedy ``act(obs [..., O]) -> action [..., A]`` for raw observations."""
        if self.members is not None:
            raise PolicyError(f"{str(self.path)!r} holds a population of {self.members} members: "
                              f"pick one with member=0..{self.members - 1} (--member)")
        actor = self.config.algorithm.make_actor(self.config, self.action_size, self.action_low,
                                                           self.action_high)
        params = jax.tree.map(jnp.asarray, self.actor_params)
        stats = jax.tree.map(jnp.asarray, self.obs_stats) if self.config.normalize_obs else None

        @jax.jit
        def act(obs):
            return actor.apply(params, normalize(stats, obs) if stats is not None else obs)

        return act


# --- writing -------------------------------------------------------------------------------------
def save_policy(path: str | Path, actor_params: Params, obs_stats: RunningStats, config: Config,
                versions: dict[str, str], *, observation_size: int, action_size: int, env_steps: int | None = None,
                members: int | None = None, action_low: float | Sequence[float] = -1.0,
                action_high: float | Sequence[float] = 1.0, extra: dict[str, Any] | None = None) -> Path:
    """Writes one policy folder (replacing one already at ``path``).

    Args:
        path: the policy folder.
        actor_params: the actor's parameters; with ``members``, every leaf stacked on a leading
            member axis of that size. The folder keeps what the algorithm's ``policy_params``
            selects (all of them by default).
        observation_size, action_size: the env's (the trainer's ``env_info``).
        obs_stats: the observation statistics (stacked the same way).
        config: the run's config (for a population: the config shared by its members; their
            traced hyper-parameters do not change the actor).
        versions: library versions (``runner.versions()``).
        env_steps: the env step the policy was taken at.
        members: the size of the member axis, or None for one agent.
        action_low, action_high: the action box the actor squashes into (the env's: a float, or
            one float per action dimension).
        extra: more JSON-serialisable facts to keep in ``policy.json`` (e.g. the members' seeds).

    Returns:
        The policy folder.

    The folder is written beside its destination and renamed into place, so a reader sees the
    old policy or the new one, never a mix.
    """
    import orbax.checkpoint as ocp

    path = Path(path).resolve()
    actor_params = config.algorithm.policy_params(actor_params)
    actor_params, obs_stats = jax.device_get((actor_params, obs_stats))
    observation_size, action_size = int(observation_size), int(action_size)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": config.to_dict(), "versions": versions,
            "env_steps": None if env_steps is None else int(env_steps), "members": members,
            "observation_size": observation_size, "action_size": action_size,
            "action_low": action_bound(action_low), "action_high": action_bound(action_high), **(extra or {})}
    with files.written_dir(path) as tmp:
        tree = {"actor": actor_params, "obs_stats": _stats_dict(obs_stats)}
        with ocp.StandardCheckpointer() as checkpointer:
            checkpointer.save(tmp / "params", tree)
        (tmp / POLICY_FILE).write_text(json.dumps(meta, indent=2))
    return path


def save_run_policy(run_dir: str | Path, state, config: Config, versions: dict[str, str], *, observation_size: int,
                    action_size: int, extra: dict[str, Any] | None = None, **box) -> Path:
    """Writes ``state``'s policy as ``run_dir/policies/<env_steps>/`` (``runner.train``'s saver);
    ``box``: ``action_low`` and ``action_high``, as ``save_policy`` takes them."""
    steps = int(state.env_steps)
    return save_policy(Path(run_dir) / POLICIES / str(steps), state.actor_params, state.obs_stats, config, versions,
                       env_steps=steps, observation_size=observation_size, action_size=action_size, extra=extra,
                       **box)


def save_population_policies(path: str | Path, states, config: Config, versions: dict[str, str], *,
                             observation_size: int, action_size: int, seeds: list[int] | None = None,
                             extra: dict[str, Any] | None = None, **box) -> Path:
    """Writes a vmapped population's policies (a leading member axis) as one policy folder."""
    members = int(jax.tree.leaves(states.actor_params)[0].shape[0])
    steps = np.asarray(states.env_steps).reshape(-1)[0]  # shared by all members (population_axes)
    return save_policy(path, states.actor_params, states.obs_stats, config, versions, env_steps=int(steps),
                       members=members, extra={**(extra or {}), **({"seeds": seeds} if seeds is not None else {})}, **box,
                       observation_size=observation_size, action_size=action_size)


# --- reading -------------------------------------------------------------------------------------
def load_policy(path: str | Path, step: int | None = None,
                member: int | None = None) -> tuple[Callable[[jax.Array], jax.Array], Config]:
    """The greedy policy saved in ``path``, ready to act.

    Args:
        path: a run folder, a policy folder, or an older layout (see the module docstring).
        step: the env step of the policy to load (a run folder's ``policies/<step>`` or
            ``checkpoints/<step>``); default the newest.
        member: which member of a saved population (required for one).

    Returns:
        ``(act, config)``: the jitted ``act(obs) -> action`` (raw observations, normalised
        inside when the run normalised them) and the run's ``Config``.

    Raises:
        PolicyError: nothing usable there; the message says what is missing.
    """
    saved = read_policy(path, step=step, member=member)
    return saved.act_fn(), saved.config


def read_policy(path: str | Path, step: int | None = None, member: int | None = None) -> SavedPolicy:
    """The arrays and facts of the policy ``load_policy`` would load (same arguments)."""
    path = Path(path)
    if not path.exists():
        raise PolicyError(f"{str(path)!r} does not exist")
    if not path.is_dir():
        raise PolicyError(f"{str(path)!r} is not a folder")
    if member is not None and member < 0:
        raise PolicyError(f"member must be >= 0, got {member}")
    saved = _find(path, step)
    if saved.config.normalize_obs and saved.obs_stats is None:
        raise PolicyError(
            f"{str(saved.path)!r} holds no observation statistics, but the run was trained with normalize_obs=True: "
            "its actor expects normalised observations, so it cannot act correctly from these parameters alone "
            "(no full-state checkpoint of the run was found either)")
    if member is not None:
        if saved.members is None:
            raise PolicyError(f"{str(saved.path)!r} holds one agent, not a population: pass no member")
        if member >= saved.members:
            raise PolicyError(f"member {member} is out of range: {str(saved.path)!r} holds {saved.members} members "
                              f"(0..{saved.members - 1})")
        pick = lambda x: np.asarray(x)[member]  # noqa: E731
        saved.actor_params = jax.tree.map(pick, saved.actor_params)
        saved.obs_stats = None if saved.obs_stats is None else jax.tree.map(pick, saved.obs_stats)
        saved.members = None
    return saved


def policy_steps(run_dir: str | Path) -> list[int]:
    """The env steps of a run folder's saved policies, oldest first."""
    folder = Path(run_dir) / POLICIES
    if not folder.is_dir():
        return []
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit() and (p / POLICY_FILE).is_file())


def _find(path: Path, step: int | None) -> SavedPolicy:
    if (path / POLICY_FILE).is_file():
        if step is not None:
            raise PolicyError(f"{str(path)!r} is one policy folder: it takes no step (pass its run folder)")
        return _read_policy_folder(path)
    steps = policy_steps(path)
    if steps:
        if step is None:
            return _read_policy_folder(path / POLICIES / str(steps[-1]))
        if step in steps:
            return _read_policy_folder(path / POLICIES / str(step))
    if (path / "checkpoints").is_dir():
        checkpoint_steps = _checkpoint_steps(path)
        if step is None and checkpoint_steps:
            return _read_checkpoint(path, checkpoint_steps[-1])
        if step in checkpoint_steps:
            return _read_checkpoint(path, step)
        if step is not None:
            known = sorted(set(steps) | set(checkpoint_steps))
            raise PolicyError(f"{str(path)!r} has no policy at step {step}; saved steps: "
                              f"{', '.join(map(str, known)) or 'none'}")
    elif step is not None:
        raise PolicyError(f"{str(path)!r} has no policy at step {step}; saved steps: "
                          f"{', '.join(map(str, steps)) or 'none'}")
    try:
        old = legacy.read_old_layout(path, restore=_restore, read_config=_config)
    except legacy.LegacyLayoutError as err:
        raise PolicyError(str(err)) from None
    if old is not None:
        return _checked(old.actor, old.obs_stats, old.config, old.path, old.layout, old.env_steps, old.members,
                        -1.0, 1.0, *legacy.sizes(old.actor))
    raise PolicyError(f"{str(path)!r} holds no saved policy (no {POLICY_FILE}, {POLICIES}/, checkpoints/ or params/)")


def _checkpoint_steps(run_dir: Path) -> list[int]:
    folder = run_dir / "checkpoints"
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit() and p.is_dir())


def _restore(path: Path, what: str) -> dict:
    import orbax.checkpoint as ocp

    try:
        with ocp.StandardCheckpointer() as checkpointer:
            return checkpointer.restore(path.resolve())
    except Exception as err:  # orbax raises many types for damaged or foreign files; all mean "unreadable"
        text = str(err).strip().splitlines()
        raise PolicyError(f"{what} {str(path)!r} cannot be read ({type(err).__name__}"
                          f"{': ' + text[0][:200] if text else ''})") from None


def _config(values, where: Path) -> Config:
    try:
        return Config.from_dict(values, drop_foreign=True)
    except (ConfigError, TypeError) as err:
        raise PolicyError(f"{str(where)!r} holds no valid config ({err})") from None


def _read_policy_folder(path: Path) -> SavedPolicy:
    try:
        meta = json.loads((path / POLICY_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PolicyError(f"{str(path / POLICY_FILE)!r} cannot be read ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyError(f"{str(path / POLICY_FILE)!r} is not a zospi policy file")
    if not isinstance(meta.get("format_version"), int) or meta["format_version"] > FORMAT_VERSION:
        raise PolicyError(f"{str(path)!r} has policy format version {meta.get('format_version')}, newer than the "
                          f"{FORMAT_VERSION} this zospi-jax reads; load it with the zospi-jax that wrote it")
    config = _config(meta.get("config"), path / POLICY_FILE)
    tree = _restore(path / "params", "policy parameters")
    saved = _checked(tree.get("actor"), tree.get("obs_stats"), config, path, "policy", meta.get("env_steps"),
                     meta.get("members"), meta["action_low"], meta["action_high"], meta.get("observation_size"),
                     meta.get("action_size"))
    saved.env = meta.get("env") if isinstance(meta.get("env"), dict) else None
    return saved


def _read_checkpoint(run_dir: Path, step: int) -> SavedPolicy:
    """The actor and statistics of a full-state checkpoint. Its shapes come from ``config.json``:
    a resume may change only fields that keep them (``checkpointing.SAFE_FIELDS``)."""
    from zospi_jax.storage import checkpointing
    from zospi_jax.trainer import make_trainer

    try:
        trainer = make_trainer(checkpointing.run_config(run_dir))
        abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), trainer.config.hyperparams())
        state, meta = checkpointing.load(run_dir, abstract, step)
    except checkpointing.CheckpointError as err:
        raise PolicyError(str(err)) from None
    config = _config(meta.get("config"), run_dir / "checkpoints" / str(step))
    return _checked(config.algorithm.policy_params(state.actor_params), _stats_dict(state.obs_stats), config,
                    run_dir / "checkpoints" / str(step), "checkpoint", int(state.env_steps), None,
                    trainer.env_info.action_low, trainer.env_info.action_high, trainer.env_info.observation_size,
                    trainer.env_info.action_size)


def _stats_dict(stats) -> dict | None:
    if stats is None:
        return None
    if isinstance(stats, RunningStats):
        return {"count": stats.count, "mean": stats.mean, "m2": stats.m2}
    return dict(stats)


def _checked(actor, stats, config: Config, path: Path, layout: str, env_steps, members, low, high,
             observation_size, action_size) -> SavedPolicy:
    """Checks the arrays against the policy parameters of the actor that ``config``'s algorithm
    builds for these sizes (``make_actor``, then ``policy_params``: any structure) and wraps them;
    refuses anything else before it is used."""
    if not actor or not isinstance(observation_size, int) or not isinstance(action_size, int):
        raise PolicyError(f"{str(path)!r} holds no actor parameters of a zospi actor, or not its sizes")
    lead = () if members is None else (int(members),)
    low, high = action_bound(low), action_bound(high)
    algorithm = config.algorithm
    model = algorithm.make_actor(config, action_size, low, high)
    expected = jax.eval_shape(lambda: algorithm.policy_params(model.init(jax.random.PRNGKey(0),
                                                                         jnp.zeros((observation_size,)))))
    expected_shapes = jax.tree.map(lambda x: lead + tuple(x.shape), expected)
    got_shapes = jax.tree.map(lambda x: tuple(np.shape(x)), actor)
    if jax.tree.structure(expected_shapes) != jax.tree.structure(got_shapes) or expected_shapes != got_shapes:
        found = [tuple(np.shape(x)) for x in jax.tree.leaves(actor)]
        raise PolicyError(f"{str(path)!r}: the actor parameters do not fit the actor of algo {config.algo} with "
                          f"actor_hidden {list(config.actor_hidden)}, {observation_size} observations and "
                          f"{action_size} actions (found arrays of shapes {found})")
    if stats is not None:
        stats = dict(stats)
        want = {"count": lead, "mean": lead + (observation_size,), "m2": lead + (observation_size,)}
        if set(stats) != set(want) or any(tuple(np.shape(stats[k])) != v for k, v in want.items()):
            raise PolicyError(f"{str(path)!r}: the observation statistics do not fit {observation_size} observations")
        stats = RunningStats(**{k: np.asarray(v) for k, v in stats.items()})
    return SavedPolicy(actor_params=jax.tree.map(np.asarray, actor), obs_stats=stats, config=config,
                       env_steps=None if env_steps is None else int(env_steps), members=members,
                       observation_size=observation_size, action_size=action_size, action_low=low,
                       action_high=high, path=path, layout=layout)
