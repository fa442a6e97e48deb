"""Run configuration: one frozen dataclass drives the CLI, ``train(config)`` and sweeps.

Every field is documented where it is declared (tyro turns these docstrings into ``--help``).
The fields come in five groups, in this order: what to run (env, algo, seed), the run length
(steps, evaluations, checkpoints), the algorithm (replay, updates, networks, exploration, the
zeroth-order step, ZOSPI-UCB), the env's settings, and performance (how the same computation
is run: scoring dtype, reset pool, matmul precision).
Fields split in two kinds (after rejax's ``algorithm.py``):

* static fields fix shapes or control flow (sizes, counts, widths, algorithm, env): they are
  part of the compiled program, and changing one recompiles;
* traced fields (``HyperParams.FIELDS``: learning rates, gamma, tau, noise scales,
  ``local_std``, ZOSPI-UCB's ``phi`` and ``mask_prob``) are float leaves of a pytree passed into the jitted functions, so that
  ``jax.vmap`` can sweep them inside one compiled call.

All values are checked by ``validate`` before anything compiles; a bad one raises
``ConfigError`` naming the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import flax.struct
import jax.numpy as jnp

from zospi_jax.envs import BRAX_BACKENDS, DEFAULT_ENV, EnvError, EnvInfo, check_env_kwargs, get_spec, make_env, wrap_env
from zospi_jax.algos import AlgorithmError, get_algorithm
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
    algo: str = "zospi"
    """Algorithm: a registered name (``zospi algos`` lists them: zospi, zeroth-order regression
    onto the best sampled action; zospi_ucb, zospi over the upper bound of a bootstrapped critic
    ensemble; td3; ddpg; sac; add your own with ``zospi_jax.algos.register_algorithm``)."""
    algo_kwargs: tuple[str, ...] = ()
    """The algorithm's own settings as key=value pairs, for algorithms that declare them (``zospi
    algos`` lists them), e.g. ``--algo sac --algo-kwargs autotune=false alpha=0.1``; read like
    env_kwargs (a mapping in Python and YAML; stored as sorted key=value text). Static."""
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

    # --- algorithm: replay and updates ---------------------------------------------------------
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

    # --- exploration and TD3 details ----------------------------------------------------------
    expl_noise: float = 0.1
    """Std of Gaussian exploration noise, as a fraction of the action half-range (traced)."""
    eps_uniform: float = 0.0
    """Probability of a uniform random behaviour action per step (authors' code: 0.1; traced)."""
    target_noise: float = 0.2
    """Std of target policy smoothing noise, fraction of the half-range (td3, zospi; traced)."""
    target_noise_clip: float = 0.5
    """Clip of the target smoothing noise, fraction of the half-range (traced)."""
    policy_delay: int = 2
    """td3: actor and target updates every policy_delay critic updates; zospi: target updates
    only (the authors' code steps the actor every update); ddpg ignores it."""

    # --- the zeroth-order step (algo=zospi) --------------------------------------------------
    n_local: int = 50
    """Candidate actions sampled around pi(s)."""
    n_global: int = 50
    """Candidate actions sampled uniformly over the action box."""
    local_dist: Literal["gaussian", "uniform"] = "gaussian"
    """Local sampling: gaussian with std local_std (paper) or uniform of half-width local_std
    (authors' code)."""
    local_std: float = 0.3
    """Scale of the local samples, as a fraction of the action half-range (traced)."""
    zo_score: Literal["first", "min", "mean"] = "first"
    """Which critic value ranks the candidates: the first critic, min or mean over critics
    (zospi_ucb ranks by its upper bound instead)."""
    zo_critic: Literal["online", "target"] = "online"
    """Which critic parameters score the candidates (zospi, zospi_ucb; static): online (the
    critic just updated) or target (its Polyak average; the authors' code scores with the
    target critic's Q1)."""
    zo_center: Literal["online", "target"] = "online"
    """Which actor's action is candidate 0 and the centre of the local samples (zospi,
    zospi_ucb; static): online pi(s), or target pi'(s) (the authors' code). The online actor is
    regressed onto a+ either way."""
    zo_mask: bool = False
    """Regress only on the states where Q(s, a+) > Q(s, centre action) under the scoring critic
    (the authors' code); the loss is averaged over those states, and is 0 when there is none
    (static). Off: every state of the batch."""
    global_range: float = 1.0
    """Half-width of the box the global samples are drawn from, as a multiple of the action
    half-range, around the box's centre (static). 1.0: the action box itself."""
    global_range_per_action_dim: bool = False
    """Multiply global_range by the action dimension (static). The authors' code draws
    (U - 0.5) * action_dim * max_action, i.e. global_range 0.5 with this on: a box that grows
    with the action dimension (which looks like a bug; the paper says uniform over the action
    space)."""
    clip_candidates: bool = True
    """Clip the global samples (and refined points) into the action box (static). The
    current action and the local samples are always clipped; the authors' code leaves the
    global samples unclipped."""
    zo_search: Literal["sample", "refine"] = "sample"
    """How a+ is searched (static): sample (Algorithm 1: one argmax over the candidates) or
    refine (the paper's Algorithm 3, consistent iteration: each global sample is first moved by
    refine_steps steps of local search; a+ is the best of pi(s), the local samples and the
    refined points). refine scores n_global * n_refine extra candidates per step and state."""
    refine_steps: int = 3
    """m, the local-search steps of each global sample (zo_search=refine; static)."""
    n_refine: int = 8
    """Gaussian samples drawn around each point per refinement step (zo_search=refine; static)."""
    refine_scale: float = 0.1
    """mu, the std of the refinement samples, as a fraction of the action half-range
    (zo_search=refine; static)."""
    refine_step: float = 1.0
    """h in (0, 1], the fraction of the way to the best refinement sample taken per step
    (zo_search=refine; static)."""
    # --- ZOSPI-UCB: bootstrapped critics and optimism (algo=zospi_ucb, Section 5) ------------
    ensemble_size: int = 5
    """K, the number of bootstrapped critics (static: it fixes the ensemble's leading axis)."""
    mask_prob: float = 0.8
    """Probability that a transition is kept in each critic's bootstrap sample (traced)."""
    phi: float = 1.0
    """Optimism of the upper bound Q+ = mean_k Q_k + phi * std_k Q_k (Eq. 4; traced)."""
    n_target_samples: int = 0
    """Uniform actions a' in the critic target max_a' Q'_k(s', a'); 0 means n_global."""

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
    score_dtype: Literal["float32", "bfloat16"] = "float32"
    """Number format of the candidate scoring pass (zospi, zospi_ucb; static). bfloat16 runs the
    critic's hidden layers on the batch x candidates rows in bfloat16 (half the memory traffic
    of that pass on a GPU) and keeps its output layer in float32; only the choice of a+ sees
    it: a+ itself, the actor's loss and every critic update stay float32."""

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
        object.__setattr__(self, "algo_kwargs", canonical_env_kwargs(self.algo_kwargs))
        validate(self)

    # --- derived ---------------------------------------------------------------------------
    @property
    def env_settings(self) -> dict[str, Any]:
        """``env_kwargs`` as the keyword arguments of the env's factory."""
        return dict(_parse_setting(item) for item in self.env_kwargs)

    @property
    def algo_settings(self) -> Any:
        """``algo_kwargs`` as the algorithm's settings object (its module's dataclass with its
        defaults filled in), or None for an algorithm that declares none."""
        return get_algorithm(self.algo).read_settings(dict(_parse_setting(item) for item in self.algo_kwargs))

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

    @property
    def target_samples(self) -> int:
        """Uniform actions in zospi_ucb's critic target (``n_target_samples`` or n_global)."""
        return self.n_target_samples or self.n_global

    @property
    def num_candidates(self) -> int:
        return 1 + self.n_local + self.n_global

    def global_half_width(self, action_size: int) -> float:
        """The global box's half-width as a multiple of the action half-range."""
        return self.global_range * (action_size if self.global_range_per_action_dim else 1)

    def hyperparams(self) -> "HyperParams":
        return HyperParams.from_config(self)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def replace(self, **changes) -> "Config":
        _check_keys(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "Config":
        """Builds a config from plain values (a parsed YAML/JSON file), checking every key
        and type."""
        return cls(**coerce_values(values))

    @classmethod
    def from_file(cls, path: str | Path) -> "Config":
        """Reads a YAML or JSON config file (a mapping of field names to values)."""
        return cls.from_dict(read_config_file(path))

    @classmethod
    def from_preset(cls, name: str, **overrides) -> "Config":
        """Preset ``name`` (``zospi_jax/presets/NAME.yaml``; ``zospi presets`` lists them) with
        ``overrides`` (Config fields) on top."""
        return cls.from_dict({**preset_values(name), **overrides})


def preset_values(name: str) -> dict[str, Any]:
    """Preset ``name``'s Config fields, checked and coerced (lists of widths as tuples); an
    unknown name or a bad file raises ``ConfigError``."""
    try:
        return coerce_values(load_preset(name).values)
    except PresetError as err:
        raise ConfigError(str(err)) from None


def coerce_values(values: Any) -> dict[str, Any]:
    """Checks a mapping of Config fields (keys and types; ints are accepted for floats, lists
    for tuples) and returns it with the values coerced to the fields' types."""
    if not isinstance(values, dict):
        raise ConfigError(f"a config must be a mapping of field names to values, got {type(values).__name__}")
    values = _upgrade(values)
    _check_keys(values)
    hints = typing.get_type_hints(Config)
    return {k: _coerce(k, v, hints[k]) for k, v in values.items()}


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
    target_noise: jnp.ndarray
    target_noise_clip: jnp.ndarray
    local_std: jnp.ndarray
    phi: jnp.ndarray
    mask_prob: jnp.ndarray

    @classmethod
    def from_config(cls, config: Config) -> "HyperParams":
        return cls(**{n: jnp.asarray(getattr(config, n), jnp.float32) for n in cls.field_names()})

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


# --- validation ----------------------------------------------------------------------------
def _fields() -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(Config)}


def _check_keys(values: dict) -> None:
    unknown = sorted(set(values) - set(_fields()))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {', '.join(map(repr, unknown))}; "
            f"allowed keys: {', '.join(_fields())}"
        )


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


def validate(config: Config) -> None:
    """Raises ``ConfigError`` for the first invalid value (types, ranges, consistency)."""
    hints = typing.get_type_hints(Config)
    for f in dataclasses.fields(config):
        _coerce(f.name, getattr(config, f.name), hints[f.name])

    c = config
    if not c.env:
        raise ConfigError("env must be a registered name (`zospi envs`) or a label, got ''")
    try:
        algorithm = get_algorithm(c.algo)
        c.algo_settings  # noqa: B018  (checks algo_kwargs against the algorithm's settings)
    except AlgorithmError as err:
        raise ConfigError(str(err)) from None
    if c.backend not in BRAX_BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BRAX_BACKENDS)}; got {c.backend!r}")
    positive = ("total_steps", "num_envs", "eval_every", "eval_episodes", "batch_size",
                "updates_per_step", "policy_delay", "keep_checkpoints", "ensemble_size",
                "reset_refresh")
    for name in positive:
        if getattr(c, name) <= 0:
            raise ConfigError(f"{name} must be a positive integer, got {getattr(c, name)}")
    for name in ("buffer_size", "start_steps", "n_local", "n_global", "seed", "episode_length",
                 "checkpoint_every", "n_target_samples", "mjx_iterations", "mjx_ls_iterations"):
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
    if not 0.0 < c.mask_prob <= 1.0:
        raise ConfigError(f"mask_prob must be in (0, 1], got {c.mask_prob}")
    if not 0.0 <= c.gamma < 1.0:
        raise ConfigError(f"gamma must be in [0, 1), got {c.gamma}")
    if not 0.0 < c.tau <= 1.0:
        raise ConfigError(f"tau must be in (0, 1], got {c.tau}")
    for name in ("actor_lr", "critic_lr", "local_std"):
        if not (math.isfinite(getattr(c, name)) and getattr(c, name) > 0.0):
            raise ConfigError(f"{name} must be a positive finite number, got {getattr(c, name)}")
    for name in ("global_range", "refine_scale"):
        if not (math.isfinite(getattr(c, name)) and getattr(c, name) > 0.0):
            raise ConfigError(f"{name} must be a positive finite number, got {getattr(c, name)}")
    if not 0.0 < c.refine_step <= 1.0:
        raise ConfigError(f"refine_step must be in (0, 1], got {c.refine_step}")
    for name in ("refine_steps", "n_refine"):
        if getattr(c, name) <= 0:
            raise ConfigError(f"{name} must be a positive integer, got {getattr(c, name)}")
    for name in ("expl_noise", "target_noise", "target_noise_clip", "phi"):
        if not (math.isfinite(getattr(c, name)) and getattr(c, name) >= 0.0):
            raise ConfigError(f"{name} must be a finite number >= 0, got {getattr(c, name)}")
    if algorithm.validate is not None:
        try:
            algorithm.validate(c)
        except ValueError as err:
            raise ConfigError(str(err)) from None


# --- env settings ------------------------------------------------------------------------------
def _parse_value(text: str) -> Any:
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


def _parse_setting(item: str) -> tuple[str, Any]:
    key, sep, text = item.partition("=")
    if not sep or not key.isidentifier():
        raise ConfigError(f"env_kwargs entries must read key=value with a Python name as key, got {item!r}")
    return key, _parse_value(text)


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
