"""A registry of env factories that users extend, and the wrapping every env gets.

``register_env(name, factory, ...)`` makes ``Config(env=name)`` and ``zospi train --env name``
build ``factory(**env_kwargs)``; the built-in envs register themselves the same way (in
``zospi_jax/envs/__init__.py``). ``wrap_env`` turns any brax ``Env`` object into the ``EnvInfo`` the
trainer runs: the env inside brax's ``EpisodeWrapper``, which counts steps and marks the time
limit in ``state.info["truncation"]`` separately from ``state.done``; the trainer does its own
auto-reset so that it can keep the true final observation.

A dict of specs rather than a library: brax's own registry (``brax.envs.register_environment``)
takes only a class and keeps no time limit, action box or source, which the trainer and
``zospi envs`` need.

A factory may be given as its import path (``"my_pkg.envs:MyEnv"``), imported when the env is
first built or its settings checked; with declared ``EnvFacts`` the env is then listed without
importing it (the built-ins register so: ``zospi envs`` imports neither jax nor brax). This
module imports them only where an env is built or wrapped.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import numbers
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence, Union

import importlib

import numpy as np

Bound = Union[float, tuple[float, ...]]
"""One end of the action box: a float for every action dimension, or one float per dimension."""

DEFAULT_EPISODE_LENGTH = 1000
"""Time limit of an env object that states none (brax's ``train`` default)."""


class EnvError(ValueError):
    """An env name, its settings or an env object is unusable; the message says what is allowed."""


@dataclass(frozen=True)
class EnvInfo:
    """An env ready for the trainer, and the facts about it the trainer needs."""

    env: Env
    """The env wrapped in ``EpisodeWrapper`` (time limit as truncation)."""
    raw: Env
    """The unwrapped env: it answers the optional diagnostics (``zospi_jax.envs.protocols``)."""
    episode_length: int
    """Steps of an evaluation episode (the training time limit too, unless the raw env has a
    ``train_episode_length``)."""
    action_low: Bound
    action_high: Bound

    @functools.cached_property
    def observation_size(self) -> int:
        """Length of an observation. Found by tracing ``reset`` (``jax.eval_shape``), not by
        brax's ``env.observation_size``, which runs a reset op by op: hundreds of small compiles,
        over a minute for MJX hopper on 2 CPU cores."""
        import jax

        return jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1]

    @property
    def action_size(self) -> int:
        return self.env.action_size


@dataclass(frozen=True)
class EnvFacts:
    """Sizes (and where the spec leaves them to the built env, time limit and action box) of a
    registered env with its default settings, declared at registration so that ``zospi envs``
    lists the env without building it.

    Declared rather than traced and cached: building every built-in env to trace its reset
    takes about 12 s on 2 otherwise idle CPU cores, more under load (the brax tasks load and
    convert their MuJoCo models, gymnax is imported), while the built-in envs' sizes are fixed
    by their code and by the versions pyproject.toml pins. A cache of traced sizes would still
    pay that on first use, needs a writable folder and a key that knows every version involved.
    Declared facts cost nothing, and tests/test_registry.py compares them with a traced reset of
    every built-in env, so a version that changes a size fails there instead of being listed.
    """

    observation_size: int
    action_size: int
    episode_length: int | None = None
    """None: the spec's (which must then give one)."""
    action_low: Bound | None = None
    """None: the spec's (which must then give one); so for ``action_high``."""
    action_high: Bound | None = None


class DeferredFactory:
    """A factory named by its import path (``"module:QualName"``) and imported on first use, with
    leading arguments bound (``DeferredFactory("pkg.mod:Bandit", "two_peak")`` builds
    ``Bandit("two_peak", **env_kwargs)``). Its signature is the target's less those arguments, so
    settings are checked as for the target itself."""

    def __init__(self, path: str, *args: Any):
        module, sep, qualname = path.partition(":")
        if not sep or not module or not qualname:
            raise EnvError(f"an env factory's import path is 'module:QualName', got {path!r}")
        self.path, self.args = path, args

    @functools.cached_property
    def target(self) -> Callable[..., Any]:
        module, _, qualname = self.path.partition(":")
        try:
            found: Any = importlib.import_module(module)
            for part in qualname.split("."):
                found = getattr(found, part)
        except (ImportError, AttributeError) as err:
            raise EnvError(f"{self.path!r} cannot be imported: {err}") from None
        return functools.partial(found, *self.args) if self.args else found

    @property
    def __signature__(self) -> inspect.Signature:
        return inspect.signature(self.target)

    def __call__(self, **env_kwargs: Any):
        return self.target(**env_kwargs)

    def __repr__(self) -> str:
        return f"DeferredFactory({', '.join(map(repr, (self.path, *self.args)))})"


@dataclass(frozen=True)
class EnvSpec:
    """A registered env: how to build it and the facts ``wrap_env`` needs about it."""

    name: str
    factory: Callable[..., Env]
    """Builds the env from its settings (a ``DeferredFactory`` where it was registered by import path)."""
    episode_length: int | None
    """Time limit in steps; None: the built env's own ``episode_length`` attribute."""
    action_low: Bound | None
    """None: the built env's own ``action_low`` attribute (or -1)."""
    action_high: Bound | None
    source: str
    """Where the env comes from: zospi_jax, brax, gymnax, or whatever the registering code says."""
    meta: Mapping[str, Any] = field(default_factory=dict)
    facts: EnvFacts | None = None
    """What ``zospi envs`` lists, declared at registration; None: found by building the env."""
    settings: Callable[[], Mapping[str, Any] | None] | None = None
    """The env's settings and their defaults (``register_env``); None: the factory's signature."""


_REGISTRY: dict[str, EnvSpec] = {}


def register_env(name: str, factory: Callable[..., Env] | str, *, episode_length: int | None,
                 action_low: Bound | Sequence[float] | None = -1.0,
                 action_high: Bound | Sequence[float] | None = 1.0, source: str = "user",
                 facts: EnvFacts | None = None, settings: Callable[[], Mapping[str, Any] | None] | None = None,
                 overwrite: bool = False, **meta) -> EnvSpec:
    """Registers ``factory`` under ``name`` for ``Config(env=name)``.

    Args:
        name: the name users give (``Config.env``, ``zospi train --env``).
        factory: ``factory(**env_kwargs) -> brax Env`` whose observations are flat vectors;
            its keyword arguments are the env's settings (``Config.env_kwargs``), checked
            against its signature before anything is built: names it takes, and a value of
            the type of the parameter's default (``check_env_kwargs``). Or its import path,
            ``"module:QualName"``, imported when first needed (``DeferredFactory``).
        episode_length: time limit in steps (truncation, not termination); None reads the
            built env's ``episode_length`` attribute (for limits that depend on a setting).
        action_low, action_high: the action box, a float or one float per action dimension;
            None reads the built env's ``action_low`` / ``action_high`` attributes.
        source: shown by ``zospi envs``.
        facts: the observation and action sizes (and the time limit and action box where the
            arguments above leave them to the built env) with the default settings, for
            ``zospi envs``; None: it builds the env to find them.
        settings: for a factory that takes ``**kwargs``: a function returning every setting
            with its default (``{name: default}``), or None where it cannot tell; called only
            when settings are checked. None: the factory's signature.
        overwrite: replace an existing registration instead of refusing it.
        **meta: free-form facts kept on the spec.

    Returns:
        The registered ``EnvSpec``.
    """
    if not overwrite and name in _REGISTRY:
        raise EnvError(f"env {name!r} is already registered (pass overwrite=True to replace it)")
    if episode_length is not None and (not isinstance(episode_length, int) or episode_length <= 0):
        raise EnvError(f"episode_length of env {name!r} must be a positive integer or None, got {episode_length!r}")
    if isinstance(factory, str):
        factory = DeferredFactory(factory)
    if facts is not None:
        facts = replace(facts, action_low=action_bound(facts.action_low), action_high=action_bound(facts.action_high))
    spec = EnvSpec(name, factory, episode_length, action_bound(action_low), action_bound(action_high), source,
                   dict(meta), facts, settings)
    if facts is not None and None in _listed(spec).values():
        raise EnvError(f"facts of env {name!r} must give the time limit and action box that the registration "
                       "leaves to the built env")
    _REGISTRY[name] = spec
    from zospi_jax import plugins

    plugins.note_registration("env", name)  # a run folder records the plug-in it came from
    return spec


def env_names() -> tuple[str, ...]:
    """Every registered name, in order of registration."""
    return tuple(_REGISTRY)


def get_spec(name: str) -> EnvSpec:
    """The spec of ``name``; an unknown name raises ``EnvError`` naming the closest ones."""
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}?" if close else f"registered: {', '.join(_REGISTRY)}"
        raise EnvError(f"unknown env {name!r}; {hint} (`zospi envs` lists them all)")
    return _REGISTRY[name]


def check_env_kwargs(name: str, env_kwargs: Mapping[str, Any]) -> None:
    """Refuses (``EnvError``, one line) settings that ``name``'s factory does not take, and a
    value whose type is not that of the setting's default: a bool for a bool, an integer for an
    int, a number (an integer too) for a float, text for text; a setting without a default, or
    with a default of another type, takes any value. Nothing is built."""
    spec = get_spec(name)
    if not env_kwargs:
        return
    settings = known_settings(spec)
    if settings is None:
        return
    allowed = list(settings)
    unknown = sorted(set(env_kwargs) - set(allowed))
    if unknown:
        raise EnvError(f"env {name!r} takes no setting {', '.join(map(repr, unknown))}; "
                       f"env_kwargs allowed: {', '.join(allowed) or 'none'}")
    for key, value in env_kwargs.items():
        wanted, got = _kind(settings[key]), _kind(value)
        if wanted is not None and got != wanted and not (wanted == "float" and got == "int"):
            raise EnvError(f"env {name!r} setting {key} takes {_KIND_TEXT[wanted]} (its default is "
                           f"{settings[key]!r}), got {value!r}")


def known_settings(spec: EnvSpec) -> dict[str, Any] | None:
    """Every setting ``spec``'s env takes, with its default (``inspect.Parameter.empty`` where it
    has none); None where that cannot be told (a factory taking ``**kwargs`` that declares none)."""
    if spec.settings is not None:
        declared = spec.settings()
        return None if declared is None else dict(declared)
    params = inspect.signature(spec.factory).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return {n: p.default for n, p in params.items()
            if p.kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD) and n != "backend"}


_KIND_TEXT = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "text"}


def _kind(value: Any) -> str | None:
    """``value``'s kind among the types an env setting is checked for (a numpy or JAX scalar
    too); None: another type."""
    if isinstance(value, (bool, np.bool_)):
        return "bool"
    if isinstance(value, str):
        return "str"
    if isinstance(value, numbers.Integral):
        return "int"
    if isinstance(value, numbers.Real):
        return "float"
    dtype = getattr(value, "dtype", None)
    if dtype is not None and np.ndim(value) == 0:
        return {"b": "bool", "i": "int", "u": "int", "f": "float"}.get(np.dtype(dtype).kind)
    return None


def make_env(name: Any, *, env_kwargs: Mapping[str, Any] | None = None, backend: str = "mjx",
             episode_length: int = 0) -> EnvInfo:
    """Builds registered env ``name`` with its settings and wraps it (``wrap_env``).

    Args:
        name: a registered name (``env_names()``), or a ``Config``, whose ``env``, ``env_kwargs``,
            ``backend`` and ``episode_length`` are then used (the other arguments must be left out).
        env_kwargs: the factory's keyword arguments.
        backend: the physics backend, passed to factories that take a ``backend`` argument.
        episode_length: > 0 overrides the env's time limit.
    """
    if not isinstance(name, str):
        if all(hasattr(name, a) for a in ("env", "env_settings", "backend", "episode_length")):  # a Config
            if env_kwargs is not None or backend != "mjx" or episode_length:
                raise EnvError("make_env(config) takes its env_kwargs, backend and episode_length from the config")
            return make_env(name.env, env_kwargs=name.env_settings, backend=name.backend,
                            episode_length=name.episode_length)
        raise EnvError(f"make_env takes an env name (str) or a Config, got {type(name).__name__}")
    spec = get_spec(name)
    env_kwargs = dict(env_kwargs or {})
    check_env_kwargs(name, env_kwargs)
    if "backend" in inspect.signature(spec.factory).parameters:
        env_kwargs["backend"] = backend
    try:
        raw = spec.factory(**env_kwargs)
    except (TypeError, ValueError) as err:
        raise EnvError(f"env {name!r} with env_kwargs {env_kwargs}: {err}") from None
    return wrap_env(raw, episode_length=episode_length or spec.episode_length,
                    action_low=spec.action_low, action_high=spec.action_high)


def describe_env(env: Any) -> dict[str, Any]:
    """What an env object is, for a run's records: its class, the import path of that class
    (``module:QualName``; None for a class defined in ``__main__`` or a function), and its physics
    backend where it has one (brax's ``PipelineEnv.backend``), else None."""
    kind = type(env)
    importable = kind.__module__ != "__main__" and "<locals>" not in kind.__qualname__
    backend = getattr(env, "backend", None)
    return {"class": kind.__name__, "import_path": f"{kind.__module__}:{kind.__qualname__}" if importable else None,
            "backend": backend if isinstance(backend, str) else None}


def wrap_env(env: Env, *, episode_length: int | None = None, action_low: Bound | Sequence[float] | None = None,
             action_high: Bound | Sequence[float] | None = None) -> EnvInfo:
    """Wraps any brax ``Env`` object for the trainer.

    Args:
        env: the env (flat observation vectors, actions in a box). Episodes may end by the env's
            own ``done`` (termination) and by the time limit (truncation).
        episode_length: the time limit; None or 0: ``env.episode_length`` if it has one, else
            ``DEFAULT_EPISODE_LENGTH``.
        action_low, action_high: the box; None: ``env.action_low`` / ``env.action_high`` if it
            has them, else -1 and 1.

    Returns:
        The ``EnvInfo``; the training time limit is ``env.train_episode_length`` where the env
        sets one (a probe env's long training episodes), else ``episode_length``.
    """
    from brax.envs.base import Env
    from brax.envs.wrappers.training import EpisodeWrapper

    if not isinstance(env, Env):
        raise EnvError(f"env must be a brax.envs.base.Env instance, got {type(env).__name__}")
    length = episode_length or getattr(env, "episode_length", None) or DEFAULT_EPISODE_LENGTH
    low = action_bound(action_low if action_low is not None else getattr(env, "action_low", -1.0))
    high = action_bound(action_high if action_high is not None else getattr(env, "action_high", 1.0))
    size = env.action_size
    for end, value in (("action_low", low), ("action_high", high)):
        if isinstance(value, tuple) and len(value) != size:
            raise EnvError(f"{end} of {type(env).__name__} has {len(value)} entries; the env has {size} actions")
    if not np.all(np.asarray(high) > np.asarray(low)):
        raise EnvError(f"action box of {type(env).__name__} is empty: action_high {high} must exceed action_low {low}")
    wrapped = EpisodeWrapper(env, episode_length=getattr(env, "train_episode_length", length), action_repeat=1)
    return EnvInfo(env=wrapped, raw=env, episode_length=int(length), action_low=low, action_high=high)


def describe(name: str, *, build: bool = False) -> dict[str, Any]:
    """The facts ``zospi envs`` lists for ``name`` with its default settings: observation and
    action sizes, time limit, action box and source.

    Args:
        name: a registered name.
        build: build the env and trace its reset (``jax.eval_shape``, nothing compiled) even
            where the registration declared the facts (``EnvFacts``); without declared facts
            the env is always built.
    """
    spec = get_spec(name)
    if spec.facts is not None and not build:
        return {"name": name, **_listed(spec), "source": spec.source}
    info = make_env(name)
    return {"name": name, "observation_size": info.observation_size, "action_size": info.action_size,
            "episode_length": info.episode_length, "action_low": info.action_low,
            "action_high": info.action_high, "source": spec.source}


def _listed(spec: EnvSpec) -> dict[str, Any]:
    """``spec.facts`` completed by the spec's own time limit and box."""
    facts = spec.facts

    def pick(declared, registered):
        return declared if declared is not None else registered

    return {"observation_size": facts.observation_size, "action_size": facts.action_size,
            "episode_length": pick(facts.episode_length, spec.episode_length),
            "action_low": pick(facts.action_low, spec.action_low),
            "action_high": pick(facts.action_high, spec.action_high)}


def action_bound(value) -> Bound | None:
    """One end of an action box as the trainer and the actor take it (``Bound``): a float, or a
    tuple of floats for per-dimension bounds (hashable, for flax modules); a number, a list or an
    array in, as given or as a policy.json keeps it."""
    if value is None:
        return None
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        return float(array)
    if array.ndim != 1:
        raise EnvError(f"an action bound must be a number or a flat list of numbers, got shape {array.shape}")
    values = tuple(float(v) for v in array)
    return values[0] if len(set(values)) == 1 else values  # the same box on every axis: a float
