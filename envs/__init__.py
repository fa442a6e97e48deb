"""Environment registry: every env the trainer runs, behind brax's ``Env`` interface.

``make_env`` returns the env wrapped in brax's ``EpisodeWrapper``, which counts steps and
marks the time limit in ``state.info["truncation"]`` separately from ``state.done``; the
trainer does its own auto-reset so that it can keep the true final observation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
from brax.envs.base import Env
from brax.envs.wrappers.training import EpisodeWrapper

from envs.maze import FourSolutionMaze
from envs.probes import ConstantReward, NanReward, OneStepBandit

MAZE = "four_solution_maze"
PROBE_ENVS = ("probe_two_peak", "probe_quadratic", "probe_narrow_far", "probe_multi_peak_6d", "probe_constant",
              "probe_nan")
BRAX_ENVS = ("hopper", "walker2d", "halfcheetah", "ant", "humanoid")
BRAX_BACKENDS = ("mjx", "generalized", "positional", "spring")
ENV_NAMES = (MAZE, *PROBE_ENVS, *BRAX_ENVS)
BRAX_EPISODE_LENGTH = 1000


@dataclass(frozen=True)
class EnvInfo:
    """An env ready for the trainer, and the facts about it the trainer needs."""

    env: Env
    """The env wrapped in ``EpisodeWrapper`` (time limit as truncation)."""
    raw: Env
    """The unwrapped env (for known answers such as the maze's optimal return)."""
    episode_length: int
    """Steps of an evaluation episode (the training time limit too, except for probe_nan)."""
    action_low: float
    action_high: float

    @functools.cached_property
    def observation_size(self) -> int:
        """Length of an observation. Found by tracing ``reset`` (``jax.eval_shape``), not by
        brax's ``env.observation_size``, which runs a reset op by op: hundreds of small compiles,
        over a minute for MJX hopper on 2 CPU cores."""
        return jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1]


def make_env(
    name: str, *, maze_size: int = 32, maze_step_penalty: float = 0.1, backend: str = "mjx",
    episode_length: int = 0,
) -> EnvInfo:
    """Builds env ``name`` (one of ``ENV_NAMES``); ``episode_length`` > 0 overrides its time limit."""
    if name == MAZE:
        raw = FourSolutionMaze(size=maze_size, step_penalty=maze_step_penalty)
        length = raw.episode_length
    elif name == "probe_two_peak":
        raw, length = OneStepBandit("two_peak"), OneStepBandit.episode_length
    elif name in ("probe_quadratic", "probe_narrow_far", "probe_multi_peak_6d"):
        raw, length = OneStepBandit(name.removeprefix("probe_")), OneStepBandit.episode_length
    elif name == "probe_constant":
        raw, length = ConstantReward(), ConstantReward.episode_length
    elif name == "probe_nan":
        raw, length = NanReward(), NanReward.episode_length
    elif name in BRAX_ENVS:
        from brax import envs as brax_envs

        raw = brax_envs.get_environment(name, backend=backend)
        length = BRAX_EPISODE_LENGTH
    else:
        raise ValueError(f"unknown env {name!r}; choose one of {', '.join(ENV_NAMES)}")
    length = episode_length or length
    return EnvInfo(
        env=EpisodeWrapper(raw, episode_length=getattr(raw, "train_episode_length", length), action_repeat=1),
        raw=raw,
        episode_length=length,
        action_low=-1.0,
        action_high=1.0,
    )
