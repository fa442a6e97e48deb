"""Evaluation helpers outside the training step: the trained greedy policy and its value."""

from __future__ import annotations

import jax.numpy as jnp

from zospi_jax.core.networks import apply_critics
from zospi_jax.core.normalization import normalize


def greedy_policy(trainer, state):
    """obs [..., O] -> greedy action [..., A] of the trained actor (normalising obs when configured)."""
    return lambda obs: trainer.policy(state.actor_params, state.obs_stats, obs)


def greedy_value(trainer, state):
    """(obs [N, O], action [N, A]) -> mean over the critics of Q(s, a) [N], for raw observations."""

    def value(obs, action):
        critic_obs = normalize(state.obs_stats, obs) if trainer.config.normalize_obs else obs
        return jnp.mean(apply_critics(trainer.nets.critic, state.critic_params, critic_obs, action), axis=0)

    return value
