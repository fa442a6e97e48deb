"""Environments: every env the trainer runs, behind brax's ``Env`` interface, by name or as an object.

The names come from a registry (``zospi_jax.envs.registry``) that users extend with ``register_env``;
this module registers the built-in ones the same way: the Four-Solution-Maze and the probe
envs (source zospi_jax), brax's locomotion tasks (brax) and, when gymnax is installed
(``pip install -e '.[gymnax]'``), its continuous-action classic-control tasks as
``gymnax/<name>`` (gymnax). ``make_env(name)`` builds a registered env and ``wrap_env(env)``
wraps any brax ``Env`` object: both return an ``EnvInfo`` whose env sits in brax's
``EpisodeWrapper`` (time limit as truncation); the trainer does its own auto-reset so that it
can keep the true final observation. Optional diagnostics an env may offer are described in
``zospi_jax.envs.protocols``.

The repository's top-level ``envs/`` is a link to this folder; the package is ``zospi_jax.envs``
(a top-level package named ``envs`` could be any project's), and its modules import one another
relatively.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect

from . import quiet

quiet.install()  # before brax and MuJoCo are first imported: their known import and deprecation messages

from .registry import (  # noqa: E402
    DEFAULT_EPISODE_LENGTH, DeferredFactory, EnvError, EnvFacts, EnvInfo, EnvSpec, check_env_kwargs, describe,
    describe_env, env_names, get_spec, make_env, register_env, wrap_env,
)

MAZE = "four_solution_maze"
DEFAULT_ENV = MAZE
"""``Config.env``'s default."""
PROBE_ENVS = ("probe_two_peak", "probe_quadratic", "probe_narrow_far", "probe_multi_peak_6d", "probe_constant",
              "probe_nan")
BRAX_ENVS = ("hopper", "walker2d", "halfcheetah", "ant", "humanoid")
BRAX_BACKENDS = ("mjx", "generalized", "positional", "spring")
BRAX_EPISODE_LENGTH = 1000
BRAX_SIZES = {"hopper": (11, 3), "walker2d": (17, 6), "halfcheetah": (17, 6), "ant": (27, 8), "humanoid": (244, 17)}
"""(observation size, action size) of the brax tasks with their default settings, for ``zospi envs``
(``EnvFacts``; tests/test_registry.py checks them against a traced reset)."""

__all__ = [
    "BRAX_BACKENDS", "BRAX_ENVS", "DEFAULT_ENV", "DEFAULT_EPISODE_LENGTH", "DeferredFactory", "EnvError", "EnvFacts",
    "EnvInfo", "EnvSpec", "MAZE", "PROBE_ENVS",
    "check_env_kwargs", "describe", "describe_env", "env_names", "get_spec", "make_env", "register_env", "wrap_env",
]


def _brax_factory(name: str):
    def factory(backend: str = "mjx", **kwargs):
        from brax import envs as brax_envs

        return brax_envs.get_environment(name, backend=backend, **kwargs)

    factory.__doc__ = f"brax's {name} (keyword arguments: the brax env class's own)."
    return factory


def _brax_settings(name: str):
    """The settings of brax's ``name`` with their defaults: the keyword parameters of its class's
    ``__init__`` and of the ones it hands ``**kwargs`` to (``PipelineEnv``: ``n_frames``, ``debug``).
    None where a class passes ``**kwargs`` on to the end of its bases (then nothing is refused)."""
    def settings():
        from brax import envs as brax_envs

        found = {}
        for cls in brax_envs._envs[name].__mro__:  # the class get_environment(name) builds
            if "__init__" not in cls.__dict__:
                continue
            params = inspect.signature(cls.__dict__["__init__"]).parameters.values()
            for p in params:
                if p.default is not p.empty and p.name != "backend":
                    found.setdefault(p.name, p.default)
            if not any(p.kind is p.VAR_KEYWORD for p in params):
                return found
        return None

    return settings


# The built-ins register by import path with declared facts: listing them (``zospi envs``) imports
# neither jax nor brax; building one imports its module. A probe's time limit is its class's
# ``episode_length``.
register_env(MAZE, "zospi_jax.envs.maze:FourSolutionMaze", episode_length=None, source="zospi_jax",
             facts=EnvFacts(2, 2, episode_length=2 * 32))  # 2N steps at the default size N = 32
_PROBES = "zospi_jax.envs.probes"
register_env("probe_two_peak", DeferredFactory(f"{_PROBES}:OneStepBandit", "two_peak"), episode_length=None,
             source="zospi_jax", facts=EnvFacts(1, 1, episode_length=1))
register_env("probe_quadratic", DeferredFactory(f"{_PROBES}:OneStepBandit", "quadratic"), episode_length=None,
             source="zospi_jax", facts=EnvFacts(1, 1, episode_length=1))
register_env("probe_narrow_far", DeferredFactory(f"{_PROBES}:OneStepBandit", "narrow_far"), episode_length=None,
             source="zospi_jax", facts=EnvFacts(1, 1, episode_length=1))
register_env("probe_multi_peak_6d", DeferredFactory(f"{_PROBES}:OneStepBandit", "multi_peak_6d"),
             episode_length=None, source="zospi_jax", facts=EnvFacts(1, 6, episode_length=1))
register_env("probe_constant", f"{_PROBES}:ConstantReward", episode_length=None, source="zospi_jax",
             facts=EnvFacts(1, 1, episode_length=10))
register_env("probe_nan", f"{_PROBES}:NanReward", episode_length=None, source="zospi_jax",
             facts=EnvFacts(1, 1, episode_length=10))
for _name in BRAX_ENVS:
    register_env(_name, _brax_factory(_name), episode_length=BRAX_EPISODE_LENGTH, source="brax",
                 facts=EnvFacts(*BRAX_SIZES[_name]), settings=_brax_settings(_name))
if importlib.util.find_spec("gymnax") is not None:
    from .gymnax_adapter import GYMNAX_ENVS, register_gymnax

    for _name in GYMNAX_ENVS:
        register_gymnax(_name)


_CLASSES = {"FourSolutionMaze": "maze", "OneStepBandit": "probes", "ConstantReward": "probes", "NanReward": "probes"}


def __getattr__(name: str):
    """The built-in env classes, imported on first use (PEP 562), like the envs themselves."""
    if name in _CLASSES:
        value = getattr(importlib.import_module(f"{__name__}.{_CLASSES[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
