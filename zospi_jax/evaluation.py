"""Evaluation helpers outside the training step: maze scores and the policy/value grid."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.maze import FourSolutionMaze
from zospi_jax.networks import apply_critics
from zospi_jax.normalization import normalize


def greedy_policy(trainer, state):
    """obs [O] -> greedy action [A] of the trained actor (normalising obs when configured)."""
    return lambda obs: trainer.policy(state.actor_params, state.obs_stats, obs)


def maze_policy_grid(trainer, state, points_per_side: int = 16):
    """Positions [M, 2], greedy actions [M, 2] and values Q1(s, pi(s)) [M] on a start grid."""
    maze: FourSolutionMaze = trainer.env_info.raw
    positions = maze.start_grid(points_per_side)

    @jax.jit
    def grid(state):
        obs = jax.vmap(maze.obs_from_position)(positions)
        actions = trainer.policy(state.actor_params, state.obs_stats, obs)
        critic_obs = normalize(state.obs_stats, obs) if trainer.config.normalize_obs else obs
        values = jnp.mean(apply_critics(trainer.nets.critic, state.critic_params, critic_obs, actions), axis=0)
        return actions, values

    actions, values = grid(state)
    return np.asarray(positions), np.asarray(actions), np.asarray(values)


def maze_nearest_region_fraction(trainer, state, points_per_side: int = 16) -> float:
    return trainer.env_info.raw.nearest_region_fraction(
        greedy_policy(trainer, state), points_per_side
    )
