"""gymnax environments behind brax's ``Env`` interface (``gymnax/<name>`` in the registry).

A gymnax env is a pair (env, params) with ``reset_env(key, params)`` and
``step_env(key, state, action, params)``. ``GymnaxEnv`` keeps the params, threads gymnax's
PRNG key through ``state.info["key"]`` and keeps gymnax's own state in
``state.pipeline_state``. gymnax folds its time limit (``params.max_steps_in_episode``) into
``done``; here ``done`` is only termination (``is_terminal`` with the time limit lifted), and
the time limit becomes ``episode_length``, which ``EpisodeWrapper`` marks as truncation, so
the trainer bootstraps through it. gymnax's own ``step`` (with auto-reset) is not used: the
trainer auto-resets and keeps the true final observation.

Written here rather than taken from rejax's ``compat``, which goes the other way (brax to
gymnax).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

NO_TIME_LIMIT = 2**30
GYMNAX_ENVS = ("Pendulum-v1", "MountainCarContinuous-v0")
"""The gymnax tasks registered by default: the continuous-action classic-control suite."""
GYMNAX_FACTS = {"Pendulum-v1": dict(observation_size=3, action_size=1, episode_length=200, action_low=-2.0,
                                    action_high=2.0),
                "MountainCarContinuous-v0": dict(observation_size=2, action_size=1, episode_length=999,
                                                 action_low=-1.0, action_high=1.0)}
"""``zospi envs``' facts of the default tasks with gymnax's default params (``envs.EnvFacts``;
tests/test_registry.py checks them against the built env), so that listing imports no gymnax."""


class GymnaxEnv(Env):
    """A continuous-action gymnax env as a brax ``Env``.

    Args:
        name: a gymnax name (``gymnax.registered_envs``) whose action space is a ``Box`` and
            whose observations are flat vectors.
        **params: replacements of fields of the env's ``EnvParams`` (e.g. ``max_torque=1.5``).
    """

    def __init__(self, name: str, **params: Any):
        import gymnax
        from gymnax.environments import spaces

        self.name = name
        self.gymnax_env, default = gymnax.make(name)
        unknown = sorted(set(params) - set(default.__dataclass_fields__))
        if unknown:
            raise ValueError(f"gymnax {name} has no parameter {', '.join(unknown)}; "
                             f"allowed: {', '.join(default.__dataclass_fields__)}")
        self.params = default.replace(**params)
        space = self.gymnax_env.action_space(self.params)
        if not isinstance(space, spaces.Box):
            raise ValueError(f"gymnax {name} has {type(space).__name__} actions; only Box actions are supported")
        self._action_size = int(space.shape[0]) if space.shape else 1
        self.action_low = jnp.broadcast_to(jnp.asarray(space.low, jnp.float32), (self._action_size,)).tolist()
        self.action_high = jnp.broadcast_to(jnp.asarray(space.high, jnp.float32), (self._action_size,)).tolist()
        self.episode_length = int(self.params.max_steps_in_episode)
        self._untimed = self.params.replace(max_steps_in_episode=NO_TIME_LIMIT)

    def reset(self, rng: jax.Array) -> State:
        k_reset, key = jax.random.split(rng)
        obs, inner = self.gymnax_env.reset_env(k_reset, self.params)
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=inner, obs=self._flat(obs), reward=zero, done=zero, metrics={},
                     info={"key": key})

    def step(self, state: State, action: jax.Array) -> State:
        key, k_step = jax.random.split(state.info["key"])
        obs, inner, reward, _, _ = self.gymnax_env.step_env(
            k_step, state.pipeline_state, jnp.reshape(action, (self._action_size,)), self.params)
        terminated = self.gymnax_env.is_terminal(inner, self._untimed)
        return state.replace(pipeline_state=inner, obs=self._flat(obs),
                             reward=jnp.reshape(reward, ()).astype(jnp.float32),
                             done=jnp.reshape(terminated, ()).astype(jnp.float32),
                             info={**state.info, "key": key})

    @staticmethod
    def _flat(obs: jax.Array) -> jax.Array:
        return jnp.reshape(obs, (-1,)).astype(jnp.float32)

    @property
    def observation_size(self) -> int:
        return int(jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[0])

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "jax"


def register_gymnax(name: str, **register_kwargs) -> None:
    """Registers gymnax's ``name`` as ``gymnax/<name>`` (its settings: ``EnvParams`` fields).

    The time limit and action box are read from the built env (its params), so a setting such
    as ``max_steps_in_episode`` or ``max_torque`` changes them too.
    """
    from .registry import EnvFacts, register_env

    def factory(**params):
        return GymnaxEnv(name, **params)

    def settings():  # the EnvParams fields with their defaults
        import gymnax

        default = gymnax.make(name)[1]
        return {key: getattr(default, key) for key in default.__dataclass_fields__}

    register_kwargs.setdefault("settings", settings)
    if name in GYMNAX_FACTS:
        register_kwargs.setdefault("facts", EnvFacts(**GYMNAX_FACTS[name]))
    register_env(f"gymnax/{name}", factory, episode_length=None, action_low=None, action_high=None,
                 source="gymnax", **register_kwargs)
