"""The Four-Solution-Maze of the ZOSPI paper (Section 6), as a pure-JAX brax ``Env``.

An ``N x N`` continuous square with four unit reward regions at the midpoints of its edges.
The start position is uniform over the map; the optimal policy walks straight to the nearest
region and stays there. Coordinates live in ``[0, N]^2``; the observation is the position
scaled to ``[-1, 1]^2``. An action is a displacement in ``[-1, 1]^2`` (so a step moves at most
one unit along each axis, and the number of steps to a region is the ceiling of the Chebyshev
distance to it). The reward is ``+10`` for every step that ends inside a region and
``-step_penalty`` otherwise. The env never terminates: episodes are cut at ``2N`` steps by the
time limit (``brax.envs.wrappers.training.EpisodeWrapper``), which is truncation, not
termination.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

REGION_REWARD = 10.0


class FourSolutionMaze(Env):
    """Four reward regions, one per edge midpoint; reach the nearest one and stay.

    Args:
        size: side ``N`` of the square map (paper: about 32).
        step_penalty: reward is ``-step_penalty`` on every step outside a region.
    """

    render_fps = 8
    """Frames per second of ``render_frames``' videos."""

    def __init__(self, size: int = 32, step_penalty: float = 0.1):
        if isinstance(size, bool) or not isinstance(size, int) or size < 2:
            raise ValueError(f"maze size must be an integer >= 2, got {size!r}")
        if not (isinstance(step_penalty, (int, float)) and 0.0 <= step_penalty < float("inf")):
            raise ValueError(f"maze step_penalty must be a finite number >= 0, got {step_penalty!r}")
        self.size = float(size)
        self.step_penalty = float(step_penalty)
        self.episode_length = 2 * int(size)
        mid = self.size / 2.0
        n = self.size
        # regions[k] = [[x_lo, y_lo], [x_hi, y_hi]]: bottom, top, left, right.
        self.regions = jnp.array(
            [
                [[mid - 0.5, 0.0], [mid + 0.5, 1.0]],
                [[mid - 0.5, n - 1.0], [mid + 0.5, n]],
                [[0.0, mid - 0.5], [1.0, mid + 0.5]],
                [[n - 1.0, mid - 0.5], [n, mid + 0.5]],
            ],
            dtype=jnp.float32,
        )

    # --- coordinates -------------------------------------------------------------------
    def obs_from_position(self, position: jax.Array) -> jax.Array:
        return position / self.size * 2.0 - 1.0

    def position_from_obs(self, obs: jax.Array) -> jax.Array:
        return (obs + 1.0) / 2.0 * self.size

    def region_distances(self, position: jax.Array) -> jax.Array:
        """Chebyshev distance from ``position`` [2] to each region's box: shape [4]."""
        lo, hi = self.regions[:, 0], self.regions[:, 1]
        gap = jnp.maximum(jnp.maximum(lo - position, position - hi), 0.0)
        return jnp.max(gap, axis=-1)

    def region_index(self, position: jax.Array) -> jax.Array:
        """Index of the region containing ``position``, or -1 outside every region."""
        inside = self.region_distances(position) <= 0.0
        return jnp.where(jnp.any(inside), jnp.argmax(inside), -1)

    def nearest_region(self, position: jax.Array) -> jax.Array:
        return jnp.argmin(self.region_distances(position))

    # --- brax Env ----------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        position = jax.random.uniform(rng, (2,), minval=0.0, maxval=self.size)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=None,
            obs=self.obs_from_position(position),
            reward=zero,
            done=zero,
            metrics={},
            info={"position": position},
        )

    def step(self, state: State, action: jax.Array) -> State:
        move = jnp.clip(action, -1.0, 1.0)
        position = jnp.clip(state.info["position"] + move, 0.0, self.size)
        inside = self.region_index(position) >= 0
        reward = jnp.where(inside, REGION_REWARD, -self.step_penalty).astype(jnp.float32)
        return state.replace(
            obs=self.obs_from_position(position),
            reward=reward,
            done=jnp.zeros((), jnp.float32),
            info={**state.info, "position": position},
        )

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jax"

    # --- known answers -----------------------------------------------------------------
    def optimal_action(self, obs: jax.Array) -> jax.Array:
        """The nearest-region policy: full speed towards the nearest region's box."""
        position = self.position_from_obs(obs)
        k = self.nearest_region(position)
        # Aim a hair inside the box so that float rounding never leaves us on its edge.
        lo, hi = self.regions[k, 0] + 1e-4, self.regions[k, 1] - 1e-4
        return jnp.clip(jnp.clip(position, lo, hi) - position, -1.0, 1.0)

    def rollout(self, policy: Callable[[jax.Array], jax.Array], positions: jax.Array):
        """Greedy rollouts of ``policy`` (obs [2] -> action [2]) from ``positions`` [M, 2].

        Returns the undiscounted returns [M] and the final positions [M, 2].
        """

        def one(position):
            state = self.reset(jax.random.PRNGKey(0))
            state = state.replace(
                obs=self.obs_from_position(position), info={"position": position}
            )

            def body(s, _):
                s = self.step(s, policy(s.obs))
                return s, s.reward

            final, rewards = jax.lax.scan(body, state, None, length=self.episode_length)
            return jnp.sum(rewards), final.info["position"]

        return jax.vmap(one)(positions)

    def optimal_return(self, num_starts: int = 4096, seed: int = 0) -> float:
        """Monte-Carlo mean return of the nearest-region policy over uniform starts."""
        starts = jax.random.uniform(
            jax.random.PRNGKey(seed), (num_starts, 2), minval=0.0, maxval=self.size
        )
        returns, _ = jax.jit(lambda p: self.rollout(self.optimal_action, p))(starts)
        return float(jnp.mean(returns))

    def start_grid(self, points_per_side: int) -> jax.Array:
        """Cell centres of a ``points_per_side``^2 grid over the map: shape [M, 2]."""
        centres = (jnp.arange(points_per_side) + 0.5) * self.size / points_per_side
        xs, ys = jnp.meshgrid(centres, centres, indexing="xy")
        return jnp.stack([xs.ravel(), ys.ravel()], axis=-1)

    def nearest_region_fraction(
        self, policy: Callable[[jax.Array], jax.Array], points_per_side: int = 16
    ) -> float:
        """Fraction of grid start states whose greedy rollout ends in the nearest region."""
        starts = self.start_grid(points_per_side)

        def score(p):
            _, final = self.rollout(policy, p)
            nearest = jax.vmap(self.nearest_region)(p)
            reached = jax.vmap(self.region_index)(final)
            return jnp.mean(reached == nearest)

        return float(jax.jit(score)(starts))

    # --- diagnostics (zospi_jax.envs.protocols) --------------------------------------------------------
    def policy_scores(self, policy: Callable[[jax.Array], jax.Array]) -> dict[str, float]:
        """``nearest_region_fraction`` of the greedy ``policy`` on a 16 x 16 start grid."""
        return {"nearest_region_fraction": self.nearest_region_fraction(policy)}

    def describe_scores(self, scores: dict[str, float]) -> str:
        fraction = scores["nearest_region_fraction"]
        return f"greedy rollout reaches the nearest region from {100 * fraction:.0f}% of starts"

    def policy_grid(self, policy: Callable[[jax.Array], jax.Array], value: Callable[[jax.Array, jax.Array], jax.Array],
                    points_per_side: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [M, 2], greedy actions [M, 2] and values ``value(obs, action)`` [M] on a start grid."""
        positions = self.start_grid(points_per_side)

        @jax.jit
        def grid(positions):
            obs = jax.vmap(self.obs_from_position)(positions)
            actions = policy(obs)
            return actions, value(obs, actions)

        actions, values = grid(positions)
        return np.asarray(positions), np.asarray(actions), np.asarray(values)

    # --- drawing: zospi_jax/envs/maze_drawing.py (matplotlib, imported only when a figure is asked for) ---
    def policy_figure(self, path: Path, policy: Callable[[jax.Array], jax.Array],
                      value: Callable[[jax.Array, jax.Array], jax.Array], title: str) -> None:
        """The greedy policy's arrows over its value on a 16 x 16 grid (``maze_drawing.policy_figure``)."""
        from . import maze_drawing

        maze_drawing.policy_figure(self, path, policy, value, title)

    def render_frames(self, act, starts: int, steps: int, width: int, height: int) -> list[np.ndarray]:
        """Frames of the greedy trajectories from ``starts`` grid starts (``maze_drawing.render_frames``)."""
        from . import maze_drawing

        return maze_drawing.render_frames(self, act, starts, steps, width, height)
