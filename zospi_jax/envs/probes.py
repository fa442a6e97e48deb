"""Probe environments with known answers (after rejax's tests/environments.py).

* ``OneStepBandit``: one step, then termination. The reward is a known function of the
  action, so the optimal action and Q(s, a) = r(a) are known. ``success_return(tol)`` gives the
  greedy return that marks an action within ``tol`` of the global optimum (the peaks are
  isotropic, so "return >= success_return(tol)" is "within tol", up to the other peaks' tails).
* ``ConstantReward``: reward 1 forever, cut by a short time limit. Bootstrapping through the
  truncation gives Q = 1 / (1 - gamma); treating the time limit as termination would give the
  much smaller truncated sum.
* ``NanReward``: reward 1, except NaN on the ``NAN_STEP``-th step of a training episode; it
  exists to test the non-finite guard (``zospi_jax.core.guards``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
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


def narrow_far_reward(action: jax.Array) -> jax.Array:
    """The two-peak bandit made harder: the high peak (1.0 at a=0.9) is half as wide (0.05)
    and farther from the initial action a~0 and from the wide low peak (0.5 at a=-0.5).

    The wide peak's basin covers [-1, 0.6]; the narrow peak is exp(-36) at a=0.6.
    """
    a = action[0]
    return 0.5 * jnp.exp(-(((a + 0.5) / 0.5) ** 2)) + jnp.exp(-(((a - 0.9) / 0.05) ** 2))


# numpy, not jax, arrays: a module-level jax array would start JAX's backend at import, before
# a multi-host run can call jax.distributed.initialize.
MULTI_PEAK_CENTRES = np.array([
    [-0.3] * 6,                              # wide and low (0.5): its basin holds a=0
    [0.5, 0.5, 0.5, -0.5, -0.5, -0.5],       # narrow, middle height (0.7)
    [-0.6, 0.6, -0.6, 0.6, -0.6, 0.6],       # narrow, middle height (0.7)
    [0.7, -0.7, 0.7, -0.7, 0.7, -0.7],       # the global peak (1.0)
], np.float32)
MULTI_PEAK_HEIGHTS = np.array([0.5, 0.7, 0.7, 1.0], np.float32)
MULTI_PEAK_WIDTHS = np.array([1.0, 0.3, 0.3, 0.5], np.float32)


def multi_peak_6d_reward(action: jax.Array) -> jax.Array:
    """Four isotropic Gaussian peaks in [-1, 1]^6, global optimum 1.0 at (0.7, -0.7, ...).

    The initial policy outputs a~0, inside the wide low peak's basin (centre -0.3 * 1, width 1):
    there the gradient of the other peaks is below exp(-9) of theirs, so gradient ascent from a=0
    climbs to the low peak (0.5); the two middle peaks (0.7) are traps for a local search that
    strays near them. Only a global search finds the high peak.
    """
    d2 = jnp.sum((action[None, :] - MULTI_PEAK_CENTRES) ** 2, axis=-1)
    return jnp.sum(MULTI_PEAK_HEIGHTS * jnp.exp(-d2 / MULTI_PEAK_WIDTHS ** 2))


REWARDS = {
    "two_peak": (two_peak_reward, (0.8,)),
    "quadratic": (quadratic_reward, (0.5,)),
    "narrow_far": (narrow_far_reward, (0.9,)),
    "multi_peak_6d": (multi_peak_6d_reward, (0.7, -0.7, 0.7, -0.7, 0.7, -0.7)),
}
"""name -> (reward function, its global optimum; the length is the action dimension)."""


class _ProbeBase(Env):
    """A probe observes the constant ``[1.0]`` (one float, the same in every state; a bandit has
    no state to tell apart), so its critic is a function of the action alone."""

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
        self.reward_fn, best = REWARDS[reward]
        super().__init__(action_size=len(best))
        self.best_action = best[0] if len(best) == 1 else best
        self.optimum = jnp.asarray(best, jnp.float32)

    def step(self, state: State, action: jax.Array) -> State:
        return state.replace(reward=self.reward_fn(action).astype(jnp.float32),
                             done=jnp.ones((), jnp.float32))

    def success_return(self, tol: float, directions: int = 4096) -> float:
        """The lowest reward on the sphere of radius ``tol`` around the optimum (both ends in
        1-D; ``directions`` random directions otherwise): a greedy return at least this high
        means an action within ``tol`` of the optimum."""
        size = self.optimum.shape[0]
        if size == 1:
            unit = jnp.array([[1.0], [-1.0]])
        else:
            unit = jax.random.normal(jax.random.PRNGKey(0), (directions, size))
            unit = jnp.concatenate([unit / jnp.linalg.norm(unit, axis=1, keepdims=True), jnp.eye(size), -jnp.eye(size)])
        return float(jnp.min(jax.vmap(self.reward_fn)(self.optimum + tol * unit)))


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
