"""The Four-Solution-Maze: geometry, time limit as truncation, the computed optimum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.envs import make_env
from zospi_jax.envs.maze import REGION_REWARD, FourSolutionMaze


def test_regions_sit_at_edge_midpoints_and_reward_inside():
    maze = FourSolutionMaze(size=32)
    for position, region in [((16.0, 0.5), 0), ((16.0, 31.5), 1), ((0.5, 16.0), 2), ((31.5, 16.0), 3), ((10.0, 10.0), -1)]:
        assert int(maze.region_index(jnp.array(position))) == region
    state = maze.reset(jax.random.PRNGKey(0))
    state = state.replace(info={"position": jnp.array([16.0, 1.8])})
    # One unit step down lands inside the bottom region: +10; a step sideways does not.
    assert float(maze.step(state, jnp.array([0.0, -1.0])).reward) == REGION_REWARD
    assert float(maze.step(state, jnp.array([1.0, 0.0])).reward) == pytest.approx(-0.1)
    # Moves are clipped to one unit per axis and to the map.
    far = maze.step(state, jnp.array([5.0, -5.0]))
    np.testing.assert_allclose(far.info["position"], [17.0, 0.8], atol=1e-6)


def test_observation_scaling_round_trips():
    maze = FourSolutionMaze(size=32)
    for p in [(0.0, 0.0), (32.0, 32.0), (16.0, 8.0)]:
        obs = maze.obs_from_position(jnp.array(p))
        assert float(jnp.max(jnp.abs(obs))) <= 1.0
        np.testing.assert_allclose(maze.position_from_obs(obs), p, atol=1e-5)


def test_time_limit_is_truncation_not_termination():
    info = make_env("four_solution_maze", env_kwargs={"size": 4})
    assert info.episode_length == 8
    state = info.env.reset(jax.random.PRNGKey(0))
    for t in range(8):
        state = info.env.step(state, jnp.zeros(2))
        assert float(state.info["truncation"]) == (1.0 if t == 7 else 0.0)
        assert float(state.done) == (1.0 if t == 7 else 0.0)


def test_optimal_return_is_computed_and_matches_the_reference_scale():
    maze = FourSolutionMaze(size=32)
    optimal = maze.optimal_return(num_starts=4096)
    # The paper's reference: about 563 for N=32 with a tiny penalty; a start inside a region gives 640.
    assert 540.0 < optimal < 600.0
    assert maze.nearest_region_fraction(maze.optimal_action, points_per_side=16) == 1.0
    # A policy that always walks to the bottom region is worse and fails the nearest-region score.
    def bottom(obs):
        p = maze.position_from_obs(obs)
        return jnp.clip(jnp.array([16.0, 0.5]) - p, -1.0, 1.0)
    returns, _ = maze.rollout(bottom, maze.start_grid(16))
    assert float(jnp.mean(returns)) < optimal - 50
    assert 0.15 < maze.nearest_region_fraction(bottom, 16) < 0.35


def test_optimal_return_exceeds_random_policy_by_far():
    maze = FourSolutionMaze(size=32)
    key = jax.random.PRNGKey(0)
    starts = jax.random.uniform(key, (512, 2), minval=0, maxval=32)
    returns, _ = maze.rollout(lambda obs: jnp.zeros(2), starts)
    assert float(jnp.mean(returns)) < 30.0
