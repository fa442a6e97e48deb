"""Probe environments with known answers (after rejax's tests/environments.py).

* ``OneStepBandit``: one step, then termination. The reward is a known function of the
  action, so the optimal action and Q(s, a) = r(a) are known.
* ``ConstantReward``: reward 1 forever, cut by a short time limit. Bootstrapping through the
  truncation gives Q = 1 / (1 - gamma); treating the time limit as termination would give the
  much smaller truncated sum.
* ``NanReward``: reward 1, except NaN on the ``NAN_STEP``-th step of a training episode; it
  exists to test the non-finite guard (``zospi_jax.guards``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


def two_peak_reward(action: jax.Array) -> jax.Array:
    """A wide low peak at a=-0.5 (0.5) and a narrow high one at a=0.8 (1.0).

    The wide peak's basin covers [-1, 0.4]: gradient ascent from any action there climbs it
    (the narrow peak is exp(-36) at a=0.2, so its gradient vanishes); only a global search
    finds a=0.8.
    """
    a = action[0]
    return 0.5 * jnp.exp(-(((a + 0.5) / 0.5) ** 2)) + jnp.exp(-(((a - 0.8) / 0.1) ** 2))


def quadratic_reward(action: jax.Array) -> jax.Array:
    """Single peak of 1 at a = (0.5, ...)."""
    return 1.0 - jnp.sum((action - 0.5) ** 2)


REWARDS = {"two_peak": (two_peak_reward, 0.8), "quadratic": (quadratic_reward, 0.5)}


class _ProbeBase(Env):
    episode_length: int = 1

    def __init__(self, action_size: int = 1):
        self._action_size = action_size

    def reset(self, rng: jax.Array) -> State:
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=None, obs=jnp.ones((1,), jnp.float32), reward=zero, done=zero,
                     metrics={}, info={})

    @property
    def observation_size(self) -> int:
        return 1

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "jax"


class OneStepBandit(_ProbeBase):
    """One step whose reward is ``REWARDS[reward][0](action)``; then the episode terminates."""

    episode_length = 1

    def __init__(self, reward: str = "two_peak"):
        super().__init__(action_size=1)
        self.reward_fn, self.best_action = REWARDS[reward]

    def step(self, state: State, action: jax.Array) -> State:
        return state.replace(reward=self.reward_fn(action).astype(jnp.float32),
                             done=jnp.ones((), jnp.float32))


class ConstantReward(_ProbeBase):
    """Reward 1 every step, never terminates; the time limit truncates after 10 steps."""

    episode_length = 10

    def step(self, state: State, action: jax.Array) -> State:
        return state.replace(reward=jnp.ones((), jnp.float32), done=jnp.zeros((), jnp.float32))


class NanReward(_ProbeBase):
    """Reward 1 per step and NaN on step ``NAN_STEP`` of an episode; the observation counts steps.

    Training episodes (``train_episode_length``) are long enough that every training env
    reaches step ``NAN_STEP`` at the same iteration, so with ``num_envs`` envs the NaN enters
    at env step ``NAN_STEP * num_envs``. Evaluations last ``episode_length`` < ``NAN_STEP``
    steps and never see it.
    """

    NAN_STEP = 50
    episode_length = 10
    train_episode_length = 1_000_000

    def step(self, state: State, action: jax.Array) -> State:
        t = state.obs[0] + 1.0
        reward = jnp.where(t == self.NAN_STEP, jnp.nan, 1.0).astype(jnp.float32)
        return state.replace(obs=jnp.reshape(t, (1,)).astype(jnp.float32), reward=reward,
                             done=jnp.zeros((), jnp.float32))

    def reset(self, rng: jax.Array) -> State:
        return super().reset(rng).replace(obs=jnp.zeros((1,), jnp.float32))
