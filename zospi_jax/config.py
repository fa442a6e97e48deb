"""Run configuration: one frozen dataclass drives the CLI, ``train(config)`` and sweeps.

Every field is documented where it is declared (tyro turns these docstrings into ``--help``).
The fields come in five groups, in this order: what to run (env, algo, seed), the run length
(steps, evaluations, checkpoints), the learner every algorithm shares (replay, updates,
networks, exploration), the env's settings, and performance (how the same
computation is run: reset pool, matmul precision).

The algorithm's own settings (ZOSPI's candidate counts, say) are not fields here: they are its
module's settings dataclass (``zospi_jax.algos``; ``zospi algos`` lists them), given as
``algo_kwargs`` (``Config(algo="zospi", algo_kwargs={"n_global": 10})``) and read as
``config.algo_settings.n_global``; ``config.with_settings(n_global=20)`` changes one. The older
flat spellings of the settings (``n_global: 10`` in a YAML file, a sweep file or a saved
config.json, ``--n-global 10`` on the command line) are translated in one place,
``coerce_values``, through which every file, preset, sweep and flag passes; in Python,
``Config(n_global=10)`` is a ``TypeError`` and ``config.replace(n_global=10)`` a ``ConfigError``
naming ``with_settings``. A setting that only another algorithm declares is an error that names
whose it is; a preset written for one algorithm may still run another (its other settings are
dropped with one warning), and so may an older run folder's config.json.

Fields split in two kinds (after rejax's ``algorithm.py``):

* static fields fix shapes or control flow (sizes, counts, widths, algorithm, env): they are
  part of the compiled program, and changing one recompiles;
* traced fields (``HyperParams``: learning rates, gamma, tau, noise scales, and the settings an
  algorithm declares ``traced``, in ``HyperParams.algo``) are float leaves of a pytree passed
  into the jitted functions, so that ``jax.vmap`` can sweep them inside one compiled call.

All values are checked by ``validate`` before anything compiles; a bad one raises
``ConfigError`` naming the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import flax.struct
import jax.numpy as jnp

from zospi_jax.envs import BRAX_BACKENDS, DEFAULT_ENV, EnvError, EnvInfo, check_env_kwargs, get_spec, make_env, wrap_env
from zospi_jax.algos import (DEFAULT_ALGORITHM, Algorithm, AlgorithmError, algorithms_declaring, all_older_setting_names,
                             all_setting_names, get_algorithm)
from zospi_jax.presets import PresetError, load_preset


RETIRED_FIELDS = ("reset_redraw",)
"""Fields older run folders may hold that no longer change anything: read and dropped.
reset_redraw chose between two schedules of the same reset-pool redraws (measured equal)."""
MOVED_TO_ENV_KWARGS = {"maze_size": ("size", 32), "maze_step_penalty": ("step_penalty", 0.1)}
"""Fields of older run folders that are now the maze's own settings: (its keyword, its default)."""


def _upgrade(values: dict[str, Any]) -> dict[str, Any]:
    """An older run folder's config in today's fields: retired fields dropped, the maze's
    settings moved into ``env_kwargs`` (where they differ from the maze's defaults)."""
    values = {k: v for k, v in values.items() if k not in RETIRED_FIELDS}
    moved = {MOVED_TO_ENV_KWARGS[k]: values.pop(k) for k in list(values) if k in MOVED_TO_ENV_KWARGS}
    changed = {key: v for (key, default), v in moved.items() if v != default}
    if changed and values.get("env", DEFAULT_ENV) == DEFAULT_ENV:  # other envs never read them
        kwargs = dict(_parse_setting(v) if isinstance(v, str) else tuple(v) for v in values.get("env_kwargs", ()))
        values["env_kwargs"] = canonical_env_kwargs({**changed, **kwargs})
    return values


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field and what is allowed."""


@dataclass(frozen=True)
class Config:
    """Everything a run needs. Defaults: ZOSPI on the Four-Solution-Maze, sized for a CPU."""

    # --- what to run ------------------------------------------------------------------------
    env: str = DEFAULT_ENV
    """Environment: a registered name (``zospi envs`` lists them all: the maze and the probe
    envs, brax's locomotion tasks, gymnax's classic control as gymnax/<name>; add your own
    with ``envs.register_env``), or only a label when an env object is passed to
    ``train(config, env=...)``."""
    env_kwargs: tuple[str, ...] = ()
    """The env's own settings as key=value pairs, e.g. ``--env-kwargs size=16 step_penalty=0.1``
    for the maze; a value reads as an integer, a number, true/false or else text. Python and
    YAML may give a mapping instead (``env_kwargs={"size": 16}``); it is stored as sorted
    key=value text, so that the field is hashable and round-trips through JSON."""
    algo: str = DEFAULT_ALGORITHM
    """Algorithm: a registered name (``zospi algos`` lists them with their summaries and their own
    settings; add your own with ``zospi_jax.algos.register_algorithm``)."""
    algo_kwargs: tuple[str, ...] = ()
    """The algorithm's own settings as key=value pairs (``zospi algos`` lists them), e.g.
    ``--algo NAME --algo-kwargs key=value other=value``; read like env_kwargs (a mapping in
    Python and YAML). On the command line and in files each may also be given by name
    (``--n-global 10``). Stored as sorted key=value text of the settings that differ from their
    defaults; ``algo_settings`` is the checked object. Static, except the settings the algorithm
    declares traced."""
    seed: int = 0
    """Random seed; the same seed gives the same run."""

    # --- run length: how long, how often to evaluate and checkpoint ----------------------------
    total_steps: int = 48_000
    """Environment interactions in total (summed over the parallel envs)."""
    num_envs: int = 8
    """Environments stepped in parallel (one vectorised step = num_envs interactions)."""
    eval_every: int = 4_000
    """Interactions between evaluations; one jitted chunk of training runs between two."""
    eval_episodes: int = 64
    """Greedy evaluation episodes (run in parallel) per evaluation."""
    checkpoint_every: int = 16_000
    """Interactions between full-state checkpoints of a run that has a run folder, rounded up
    to the end of a chunk (checkpoints are taken between chunks); 0: only at the end. Safe to
    change when resuming (docs/checkpoints.md)."""
    keep_checkpoints: int = 2
    """How many of the newest checkpoints RUN_DIR/checkpoints keeps."""

    # --- the learner every algorithm shares: replay and updates -----------------------------
    buffer_size: int = 0
    """Replay capacity in transitions; 0 means min(total_steps, 1_000_000)."""
    batch_size: int = 128
    """Transitions per gradient update."""
    updates_per_step: int = 4
    """Gradient updates per vectorised env step (per num_envs interactions)."""
    start_steps: int = 4_000
    """Interactions with uniform random actions before learning starts."""

    # --- networks and optimiser ---------------------------------------------------------------
    actor_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor MLP."""
    critic_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of each critic MLP."""
    actor_lr: float = 1e-3
    """Actor Adam learning rate (traced)."""
    critic_lr: float = 1e-3
    """Critic Adam learning rate (traced)."""
    gamma: float = 0.99
    """Discount factor (traced)."""
    tau: float = 0.005
    """Polyak factor of the target networks (traced)."""

    # --- exploration ----------------------------------------------------------------------------
    expl_noise: float = 0.1
    """Std of Gaussian exploration noise, as a fraction of the action half-range (traced)."""
    eps_uniform: float = 0.0
    """Probability of a uniform random behaviour action per step (authors' code: 0.1; traced)."""

    # --- env: the task's own settings ------------------------------------------------------------
    backend: str = "mjx"
    """Physics backend of brax tasks: mjx (MuJoCo's own solver, as in the paper's MuJoCo tasks;
    the default), generalized, positional or spring."""
    normalize_obs: bool = False
    """Normalise observations by running mean and std (off by default, as in the paper)."""
    episode_length: int = 0
    """Time limit in steps (truncation); 0 means the env's own (``zospi envs`` lists them)."""
    mjx_solver: Literal["default", "newton", "cg"] = "default"
    """Constraint solver of a brax task on the mjx backend: default (the task's own), newton, or
    cg (fewer operations per iteration; what the MJX docs recommend on TPU; static)."""
    mjx_iterations: int = 0
    """Solver iterations of a brax MJX task; 0: the task's own (static)."""
    mjx_ls_iterations: int = 0
    """Line-search iterations of a brax MJX task's solver; 0: the task's own (static)."""
    mjx_jacobian: Literal["default", "auto", "dense", "sparse"] = "default"
    """Constraint Jacobian of a brax MJX task: default (the task's own), auto, dense or sparse
    (the MJX docs' choice on TPU; static)."""

    # --- performance: how the same computation is run ---------------------------------------
    reset_refresh: int = 16
    """Vectorised steps between redraws of the pool of reset states that finished envs restart
    from (static). One batched reset per this many steps instead of one on nearly every step;
    an env that finishes twice within it restarts from the same initial state. 1: fresh every step."""

    diagnostics: bool = True
    """Compute the algorithm's own diagnostics every actor step (``zospi algos`` names them; the
    columns after q_mean in metrics.csv, the diagnostics/ tags in TensorBoard; static). They are
    reductions of values the update already computes (experiments/bench_updates.py --diagnostics
    measures the cost); off: those columns are left out."""

    matmul_precision: Literal["default", "high", "highest"] = "default"
    """Precision of float32 matmuls inside the run (``jax.default_matmul_precision``; static).
    default: the backend's (TPUs then use one bfloat16 pass, GPUs may use TF32); highest: full
    float32 everywhere."""

    def __post_init__(self):
        object.__setattr__(self, "env_kwargs", canonical_env_kwargs(self.env_kwargs))
        settings = read_algo_settings(self.algo, self.algo_kwargs)
        object.__setattr__(self, "algo_kwargs", non_default_settings(settings))
        self.__dict__["algo_settings"] = settings  # the cached_property below, read once here
        validate(self)

    # --- derived ---------------------------------------------------------------------------
    @functools.cached_property
    def algorithm(self) -> Algorithm:
        """The registered algorithm ``algo`` names (``zospi_jax.algos.get_algorithm``), looked up once."""
        return get_algorithm(self.algo)

    @functools.cached_property
    def algo_settings(self) -> Any:
        """The algorithm's settings object (its module's dataclass, ``algo_kwargs`` over its
        defaults), or None for an algorithm that declares none; ``__post_init__`` fills it in as
        it checks them."""
        return self.algorithm.read_settings(settings_mapping(self.algo_kwargs))

    @property
    def env_settings(self) -> dict[str, Any]:
        """``env_kwargs`` as the keyword arguments of the env's factory."""
        return dict(_parse_setting(item) for item in self.env_kwargs)

    @property
    def replay_capacity(self) -> int:
        return self.buffer_size or min(self.total_steps, 1_000_000)

    @property
    def iterations_per_chunk(self) -> int:
        """Vectorised env steps per jitted chunk."""
        return self.eval_every // self.num_envs

    @property
    def num_chunks(self) -> int:
        return math.ceil(self.total_steps / (self.iterations_per_chunk * self.num_envs))

    def hyperparams(self) -> "HyperParams":
        return HyperParams.from_config(self)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def replace(self, **changes) -> "Config":
        """A copy with ``changes`` to fields (``algo_kwargs`` replaced whole; ``with_settings``
        changes single settings). A change of ``algo`` without ``algo_kwargs`` keeps this
        config's settings that the new algorithm also declares and drops the others."""
        unknown = sorted(set(changes) - set(_fields()))
        if unknown:
            named = [n for n in unknown if n in all_setting_names()]
            if named:
                raise ConfigError(f"{', '.join(named)}: not a Config field but an algorithm's setting; "
                                  f"use config.with_settings({named[0]}=...)")
            _check_keys(changes)
        if "algo" in changes and changes["algo"] != self.algo and "algo_kwargs" not in changes:
            try:
                own = set(get_algorithm(changes["algo"]).setting_names)
            except (AlgorithmError, TypeError):
                own = set()  # the bad name is the error Config(...) reports
            kept = [item for item in self.algo_kwargs if item.partition("=")[0] in own]
            return dataclasses.replace(self, **{**changes, "algo_kwargs": tuple(kept)})
        return dataclasses.replace(self, **changes)

    def with_settings(self, **settings) -> "Config":
        """A copy with the algorithm's ``settings`` changed by name, the others kept
        (``config.with_settings(n_global=20)``); a name the algorithm does not declare is an error."""
        return dataclasses.replace(self, algo_kwargs={**settings_mapping(self.algo_kwargs), **settings})

    def merged(self, changes: dict[str, Any]) -> "Config":
        """A copy with ``changes`` as a file or sweep gives them: fields and the algorithm's
        settings by name or in ``algo_kwargs`` (merged key by key), through ``coerce_values``."""
        if "algo" in changes and changes["algo"] != self.algo:
            return self.replace(algo=changes["algo"]).merged({k: v for k, v in changes.items() if k != "algo"})
        return Config.from_dict(merge_layers(coerce_values(self.to_dict()), coerce_values({"algo": self.algo, **changes})))

    @classmethod
    def from_dict(cls, values: dict[str, Any], *, drop_foreign: bool = False) -> "Config":
        """Builds a config from plain values (a parsed YAML/JSON file), checking every key
        and type. A setting only other algorithms declare is an error naming whose it is, unless
        ``drop_foreign``: values shared by several algorithms (an experiment's base), or the
        config.json of a run folder, whose older versions stored every algorithm's settings as
        fields; then they are dropped (``drop_foreign_settings``)."""
        values = coerce_values(values)
        if drop_foreign:
            values = drop_foreign_settings(values)[0]
        return cls(**values)

    @classmethod
    def from_file(cls, path: str | Path) -> "Config":
        """Reads a YAML or JSON config file (a mapping of field names to values)."""
        return cls.from_dict(read_config_file(path))

    @classmethod
    def from_preset(cls, name: str, **overrides) -> "Config":
        """Preset ``name`` (``zospi_jax/presets/NAME.yaml``; ``zospi presets`` lists them) with
        ``overrides`` (Config fields) on top. A preset written for another algorithm still runs:
        its settings that the chosen algorithm does not declare are dropped, with one
        ``UserWarning`` naming them (``drop_foreign_settings``); an override is explicit, and such a
        setting there is an error."""
        import warnings

        preset = preset_values(name)
        kept, note = layer_for(preset, overrides.get("algo", preset.get("algo", DEFAULT_ALGORITHM)), f"preset {name}")
        if note:
            warnings.warn(note, UserWarning, stacklevel=2)
        return cls.from_dict(merge_layers(kept, coerce_values({"algo": kept.get("algo", DEFAULT_ALGORITHM),
                                                               **overrides})))


def preset_values(name: str) -> dict[str, Any]:
    """Preset ``name``'s Config fields, checked and coerced (lists of widths as tuples); an
    unknown name or a bad file raises ``ConfigError``."""
    try:
        return coerce_values(load_preset(name).values)
    except PresetError as err:
        raise ConfigError(str(err)) from None


def coerce_values(values: Any) -> dict[str, Any]:
    """The one translation of plain values (a parsed YAML/JSON file, a preset, a sweep's changes,
    flags, a saved config.json) into Config's spelling: older fields upgraded, the algorithms'
    settings given by name (``n_global: 10``, the flat spelling of files, flags and older run
    folders) moved into ``algo_kwargs`` (a mapping, where a setting by name wins over an entry of
    the same name), an older name an algorithm reads (TD3's ``policy_delay``) turned into the
    settings it stands for, keys and types checked (ints are accepted for floats, lists for
    tuples). ``Config`` checks the settings themselves; layers in this form merge with
    ``merge_layers``."""
    if not isinstance(values, dict):
        raise ConfigError(f"a config must be a mapping of field names to values, got {type(values).__name__}")
    values = _upgrade(values)
    fields = _fields()
    by_name = {k: v for k, v in values.items() if k not in fields}
    _check_keys(values)
    values = {k: v for k, v in values.items() if k in fields}
    if "algo_kwargs" in values or by_name:
        try:
            kwargs = settings_mapping(values.get("algo_kwargs", ()))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"algo_kwargs: {err}" if not isinstance(err, ConfigError) else str(err)) from None
        older = {k: by_name.pop(k) for k in sorted(all_older_setting_names() & set(by_name))}
        if older:
            try:
                algorithm = get_algorithm(values.get("algo", DEFAULT_ALGORITHM))
            except (AlgorithmError, TypeError):
                algorithm = None  # the bad name is the error Config reports
            for old, value in older.items():  # policy_delay=3: TD3's actor_every and target_every
                for name in (algorithm.older_settings.get(old, ()) if algorithm else ()):
                    if name not in by_name and name not in kwargs:  # the setting's own name wins
                        by_name[name] = value
        values["algo_kwargs"] = {**kwargs, **by_name}
    hints = typing.get_type_hints(Config)
    return {k: _coerce(k, v, hints[k]) if k != "algo_kwargs" else v for k, v in values.items()}


def merge_layers(*layers: dict[str, Any]) -> dict[str, Any]:
    """Layers of values in ``coerce_values``' form, later over earlier: fields replaced,
    ``algo_kwargs`` merged key by key (a preset's candidate counts stay when a flag sets one more)."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            if key == "algo_kwargs":
                merged[key] = {**settings_mapping(merged.get(key, {})), **settings_mapping(value)}
            else:
                merged[key] = value
    return merged


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The checked mapping of a YAML or JSON config file (``coerce_values``)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        text = path.read_text()
        values = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"config file {str(path)!r} is not valid YAML/JSON: {first}") from None
    return coerce_values(values if values is not None else {})


@flax.struct.dataclass
class HyperParams:
    """The traced (sweepable) floats: a pytree of scalar arrays passed into jitted code."""

    actor_lr: jnp.ndarray
    critic_lr: jnp.ndarray
    gamma: jnp.ndarray
    tau: jnp.ndarray
    expl_noise: jnp.ndarray
    eps_uniform: jnp.ndarray
    algo: dict[str, jnp.ndarray]
    """The algorithm's traced settings by name (``Algorithm.traced``: ZOSPI's ``local_std``, TD3's
    ``target_noise``, ...)."""

    @classmethod
    def from_config(cls, config: Config) -> "HyperParams":
        traced = config.algorithm.traced
        return cls(**{n: jnp.asarray(getattr(config, n), jnp.float32) for n in cls.field_names()},
                   algo={n: jnp.asarray(getattr(config.algo_settings, n), jnp.float32) for n in traced})

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The traced Config fields every algorithm shares (``algo`` holds the algorithm's own)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "algo")


# --- validation ----------------------------------------------------------------------------
def _fields() -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(Config)}


def _check_keys(values: dict) -> None:
    """Refuses keys that are neither a field nor any registered algorithm's setting (by its own or
    an older name)."""
    unknown = sorted(set(values) - set(_fields()) - all_setting_names() - all_older_setting_names())
    if unknown:
        try:
            algorithm = get_algorithm(values.get("algo", DEFAULT_ALGORITHM))
            own = f"; and algo {algorithm.name}'s settings: {', '.join(algorithm.setting_names) or 'none'}"
        except (AlgorithmError, TypeError):
            own = ""
        raise ConfigError(
            f"unknown config key(s) {', '.join(map(repr, unknown))}; "
            f"allowed keys: {', '.join(_fields())}{own}"
        )


def settings_mapping(value: Any) -> dict[str, Any]:
    """``algo_kwargs`` in any accepted form (a mapping, ``key=value`` text, pairs) as a mapping."""
    if isinstance(value, dict):
        return dict(value)
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"algo_kwargs must be key=value pairs or a mapping, got {value!r}")
    return dict(_parse_setting(v, "algo_kwargs") if isinstance(v, str) else tuple(v) for v in value)


def foreign_settings_message(algo: str, names: list[str]) -> str:
    """The error for settings given explicitly to ``algo`` that only other algorithms declare."""
    groups: dict[tuple[str, ...], list[str]] = {}
    for name in names:
        groups.setdefault(algorithms_declaring(name), []).append(name)
    whose = "; ".join(f"{', '.join(group)}: {'settings' if len(group) > 1 else 'a setting'} of {', '.join(owners)}"
                      for owners, group in groups.items())
    own = get_algorithm(algo).setting_names
    return f"algo {algo} does not declare {whose} ({algo}'s own: {', '.join(own) or 'none'}; zospi algos)"


def drop_foreign_settings(values: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Values in ``coerce_values``' form without the ``algo_kwargs`` entries that only algorithms
    other than ``values["algo"]`` declare, and the names dropped: a preset written for another
    algorithm, or the config.json of an older version. An unknown algorithm is left for
    ``Config`` to report."""
    try:
        own = set(get_algorithm(values.get("algo", DEFAULT_ALGORITHM)).setting_names)
    except (AlgorithmError, TypeError):
        return values, []
    if not values.get("algo_kwargs"):
        return values, []
    mapping = settings_mapping(values["algo_kwargs"])
    others = all_setting_names() - own
    dropped = sorted(k for k in mapping if k in others)
    return {**values, "algo_kwargs": {k: v for k, v in mapping.items() if k not in others}}, dropped


def layer_for(layer: dict[str, Any], algo: str, name: str) -> tuple[dict[str, Any], str | None]:
    """A layer of values written for any algorithm (a preset, a config file; ``coerce_values``'
    form) as ``algo`` runs it: without the settings ``algo`` does not declare, and the one line
    that names them (None when nothing is dropped). The layer's own ``algo``, if any, is kept."""
    kept, dropped = drop_foreign_settings({**layer, "algo": algo})
    kept = {k: v for k, v in kept.items() if k != "algo" or "algo" in layer}
    return kept, f"{name}: {dropped_line(algo, dropped)}" if dropped else None


def dropped_line(algo: str, dropped: list[str]) -> str:
    """One line naming the settings dropped because ``algo`` does not declare them."""
    return (f"dropped {', '.join(dropped)}: setting(s) of {', '.join(sorted({a for n in dropped for a in algorithms_declaring(n)}))}, "
            f"which algo {algo} does not declare")


def read_algo_settings(algo: Any, algo_kwargs: Any) -> Any:
    """``algo``'s checked settings object from ``algo_kwargs`` (any accepted form); raises
    ``ConfigError``, naming whose a setting is when only other algorithms declare it."""
    try:
        algorithm = get_algorithm(algo)
    except (AlgorithmError, TypeError) as err:
        raise ConfigError(str(err) if isinstance(err, AlgorithmError) else f"algo must be a name, got {algo!r}") from None
    mapping = settings_mapping(algo_kwargs)
    foreign = sorted(set(mapping) & (all_setting_names() - set(algorithm.setting_names)))
    if foreign:
        raise ConfigError(foreign_settings_message(algorithm.name, foreign))
    try:
        return algorithm.read_settings(mapping)
    except AlgorithmError as err:
        raise ConfigError(str(err)) from None


def non_default_settings(settings: Any) -> tuple[str, ...]:
    """``settings``' entries that differ from their defaults as sorted key=value text."""
    if settings is None:
        return ()
    return tuple(sorted(f"{f.name}={_render_value(getattr(settings, f.name))}" for f in dataclasses.fields(settings)
                        if getattr(settings, f.name) != f.default))


def _jsonable(value):
    return list(value) if isinstance(value, tuple) else value


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """Checks a plain value against a field's annotation; ints are accepted for floats."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")
        return value
    if origin is tuple and typing.get_args(hint)[0] is str:
        try:
            return canonical_env_kwargs(value)
        except ConfigError as err:
            raise ConfigError(f"{name}: {err}") from None
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{name} must be a list of integers, got {value!r}")
        return tuple(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    return value


def check_budget(c: Config) -> None:
    """Raises ``ConfigError`` unless a run of ``c`` trains exactly ``total_steps`` interactions:
    whole chunks of ``eval_every``, each whole vectorised steps of ``num_envs``, with at least one
    update after the ``start_steps`` warm-up. Checked where a run starts (``driver.run``, ``zospi
    train``), not by every Config: a config only benchmarked or stepped needs no budget."""
    if c.total_steps % c.num_envs:
        raise ConfigError(f"total_steps ({c.total_steps}) must be a multiple of num_envs ({c.num_envs}): each "
                          f"vectorised step is num_envs interactions (e.g. --total-steps "
                          f"{-(-c.total_steps // c.num_envs) * c.num_envs})")
    fits = next(d for d in range(c.eval_every - c.eval_every % c.num_envs, 0, -c.num_envs) if c.total_steps % d == 0)
    if c.eval_every % c.num_envs:
        raise ConfigError(f"eval_every ({c.eval_every}) must be a multiple of num_envs ({c.num_envs}): a chunk is whole "
                          f"vectorised steps of num_envs interactions (e.g. --eval-every {fits})")
    if c.total_steps % c.eval_every:
        raise ConfigError(f"total_steps ({c.total_steps}) must be a multiple of eval_every ({c.eval_every}): a run is "
                          f"whole chunks of eval_every steps, each ended by an evaluation (e.g. --eval-every {fits} "
                          f"or --total-steps {-(-c.total_steps // c.eval_every) * c.eval_every})")
    if c.start_steps >= c.total_steps:
        raise ConfigError(f"start_steps ({c.start_steps}) must be below total_steps ({c.total_steps}): the first update "
                          "comes after start_steps interactions of random actions, so this run would never learn")


def validate(config: Config) -> None:
    """Raises ``ConfigError`` for the first invalid value (types, ranges, consistency)."""
    hints = typing.get_type_hints(Config)
    for f in dataclasses.fields(config):
        _coerce(f.name, getattr(config, f.name), hints[f.name])

    c = config
    if not c.env:
        raise ConfigError("env must be a registered name (`zospi envs`) or a label, got ''")
    algorithm = c.algorithm  # known: __post_init__ read its settings
    if c.backend not in BRAX_BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BRAX_BACKENDS)}; got {c.backend!r}")
    positive = ("total_steps", "num_envs", "eval_every", "eval_episodes", "batch_size",
                "updates_per_step", "keep_checkpoints", "reset_refresh")
    for name in positive:
        if getattr(c, name) <= 0:
            raise ConfigError(f"{name} must be a positive integer, got {getattr(c, name)}")
    for name in ("buffer_size", "start_steps", "seed", "episode_length", "checkpoint_every",
                 "mjx_iterations", "mjx_ls_iterations"):
        if getattr(c, name) < 0:
            raise ConfigError(f"{name} must be >= 0, got {getattr(c, name)}")
    if not c.actor_hidden or not c.critic_hidden or min(c.actor_hidden + c.critic_hidden) <= 0:
        raise ConfigError("actor_hidden and critic_hidden must be non-empty lists of positive widths")
    mjx = ("mjx_solver", "mjx_iterations", "mjx_ls_iterations", "mjx_jacobian")
    if any(getattr(c, n) not in ("default", 0) for n in mjx) and c.backend != "mjx":
        raise ConfigError(f"{', '.join(mjx)} apply to brax tasks on the mjx backend only; backend is {c.backend!r}")
    if c.eval_every < c.num_envs:
        raise ConfigError(
            f"eval_every ({c.eval_every}) must be >= num_envs ({c.num_envs}): a chunk is at least one vectorised step"
        )
    if c.batch_size > c.replay_capacity:
        raise ConfigError(
            f"batch_size ({c.batch_size}) must not exceed the replay capacity ({c.replay_capacity}; "
            "buffer_size, or total_steps when buffer_size is 0)"
        )
    if c.replay_capacity < c.num_envs:
        raise ConfigError(f"replay capacity ({c.replay_capacity}) must hold at least num_envs ({c.num_envs}) transitions")
    for name in ("eps_uniform",):
        if not 0.0 <= getattr(c, name) <= 1.0:
            raise ConfigError(f"{name} is a probability and must be in [0, 1], got {getattr(c, name)}")
    if not 0.0 <= c.gamma < 1.0:
        raise ConfigError(f"gamma must be in [0, 1), got {c.gamma}")
    if not 0.0 < c.tau <= 1.0:
        raise ConfigError(f"tau must be in (0, 1], got {c.tau}")
    for name in ("actor_lr", "critic_lr"):
        if not (math.isfinite(getattr(c, name)) and getattr(c, name) > 0.0):
            raise ConfigError(f"{name} must be a positive finite number, got {getattr(c, name)}")
    for name in ("expl_noise",):
        if not (math.isfinite(getattr(c, name)) and getattr(c, name) >= 0.0):
            raise ConfigError(f"{name} must be a finite number >= 0, got {getattr(c, name)}")
    if algorithm.validate is not None:
        try:
            algorithm.validate(c)
        except ValueError as err:
            raise ConfigError(str(err)) from None


# --- env settings ------------------------------------------------------------------------------
def parse_setting_value(text: str) -> Any:
    """A key=value setting's text as an integer, a number, true/false or else the text itself."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _render_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return repr(value) if isinstance(value, float) else str(value)
    raise ConfigError(f"an env setting must be a number, true/false or text, got {value!r}")


def _parse_setting(item: str, field: str = "env_kwargs") -> tuple[str, Any]:
    key, sep, text = item.partition("=")
    if not sep or not key.isidentifier():
        raise ConfigError(f"{field} entries must read key=value with a Python name as key, got {item!r}")
    return key, parse_setting_value(text)


def canonical_env_kwargs(value: Any) -> tuple[str, ...]:
    """``Config.env_kwargs`` in its stored form: sorted ``key=value`` text, one entry per key.

    Args:
        value: a mapping, or a sequence of ``key=value`` strings or ``(key, value)`` pairs.
    """
    if isinstance(value, dict):
        pairs = list(value.items())
    elif isinstance(value, (list, tuple)):
        pairs = [_parse_setting(v) if isinstance(v, str) else tuple(v) for v in value]
    else:
        raise ConfigError(f"env_kwargs must be key=value pairs or a mapping, got {value!r}")
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"env_kwargs gives a key twice: {sorted(k for k in keys if keys.count(k) > 1)[0]!r}")
    items = sorted(f"{k}={_render_value(v)}" for k, v in pairs)
    for item in items:
        _parse_setting(item)
    return tuple(items)


def check_env(config: Config) -> None:
    """Refuses a ``config.env`` that is not registered (naming the closest names) or
    ``env_kwargs`` its factory does not take; nothing is built. ``train`` calls it when no env
    object is given."""
    try:
        get_spec(config.env)
        check_env_kwargs(config.env, config.env_settings)
    except EnvError as err:
        raise ConfigError(str(err)) from None


def resolve_env(config: Config, env: Any = None) -> EnvInfo:
    """The ``EnvInfo`` a run trains on: ``env`` (a brax ``Env`` object, wrapped, with
    ``config.episode_length`` > 0 as its time limit; or an ``EnvInfo``), else the registered
    ``config.env`` built with its settings, checked first. Raises ``ConfigError``."""
    if isinstance(env, EnvInfo):
        return env
    if env is None:
        check_env(config)
    try:
        if env is not None:
            return wrap_env(env, episode_length=config.episode_length)
        return make_env(config.env, env_kwargs=config.env_settings, backend=config.backend,
                        episode_length=config.episode_length)
    except EnvError as err:
        raise ConfigError(str(err)) from None
