"""``GymnaxEnv``: a continuous-action gymnax env as a brax ``Env`` (see ``gymnax_adapter``, which
registers the tasks; this module is imported only when one is built)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

NO_TIME_LIMIT = 2**30
"""gymnax's own time limit, lifted (``max_steps_in_episode``): the time limit is ``episode_length``."""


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
