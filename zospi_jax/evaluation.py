"""Evaluation helpers outside the training step: maze scores and the policy/value grid."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.maze import FourSolutionMaze
from zospi_jax.networks import apply_critics


def greedy_policy(trainer, actor_params):
    """obs [O] -> greedy action [A] of the trained actor."""
    return lambda obs: trainer.nets.actor.apply(actor_params, obs)


def maze_policy_grid(trainer, state, points_per_side: int = 16):
    """Positions [M, 2], greedy actions [M, 2] and values Q1(s, pi(s)) [M] on a start grid."""
    maze: FourSolutionMaze = trainer.env_info.raw
    positions = maze.start_grid(points_per_side)

    @jax.jit
    def grid(actor_params, critic_params):
        obs = jax.vmap(maze.obs_from_position)(positions)
        actions = trainer.nets.actor.apply(actor_params, obs)
        values = jnp.mean(apply_critics(trainer.nets.critic, critic_params, obs, actions), axis=0)
        return actions, values

    actions, values = grid(state.actor_params, state.critic_params)
    return np.asarray(positions), np.asarray(actions), np.asarray(values)


def maze_nearest_region_fraction(trainer, actor_params, points_per_side: int = 16) -> float:
    return trainer.env_info.raw.nearest_region_fraction(
        greedy_policy(trainer, actor_params), points_per_side
    )
