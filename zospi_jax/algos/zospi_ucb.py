"""ZOSPI-UCB (Sun et al. 2020, Section 5, Eq. 3-4, Algorithm 4): ZOSPI over the upper bound
Q+ = mean_k Q_k + phi * std_k Q_k of K bootstrapped critics.

Each critic learns from the transitions its Bernoulli(mask_prob) bootstrap mask keeps
(``zospi_jax.core.bootstrap``), towards its own target max_i Q'_k(s', a_i) over
``target_samples`` uniform actions; no target smoothing; the actor and the targets step
on every update (``actor_every`` and ``target_every``: ZOSPI's targets step every 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp

from zospi_jax.algos.base import LearnerView, Networks, NextValue, RunConfig, Schedule, check_update_schedule
from zospi_jax.algos.registry import Algorithm, register_algorithm
from zospi_jax.algos.zospi import (ZEROTH_ORDER_DIAGNOSTICS, ZerothOrderSettings, make_zeroth_order_actor_loss,
                                   scored_candidates)
from zospi_jax.core.bootstrap import sampled_max_next_value, uniform_target_actions, upper_confidence_bound


@dataclass(frozen=True)
class ZospiUcbSettings(ZerothOrderSettings):
    """ZOSPI-UCB's own settings: the zeroth-order search's (ranked by the upper bound), and the
    ensemble's. ``local_std``, ``mask_prob`` and ``phi`` are traced."""

    ensemble_size: int = 5
    """K, the number of bootstrapped critics (it fixes the ensemble's leading axis)."""
    mask_prob: float = 0.8
    """Probability that a transition is kept in each critic's bootstrap sample (traced)."""
    phi: float = 1.0
    """Optimism of the upper bound Q+ = mean_k Q_k + phi * std_k Q_k (Eq. 4; traced)."""
    n_target_samples: int = 0
    """Uniform actions a' in the critic target max_a' Q'_k(s', a'); 0 means n_global."""
    actor_every: int = 1
    """The actor steps on every ``actor_every``-th critic update."""
    target_every: int = 1
    """The target networks are Polyak-averaged on every ``target_every``-th critic update
    (Algorithm 4: every update)."""

    def __post_init__(self):
        super().__post_init__()
        check_update_schedule(self)
        if self.ensemble_size < 2:
            raise ValueError(f"ensemble_size must be >= 2 (std over one critic is 0), got {self.ensemble_size}")
        if not 0.0 < self.mask_prob <= 1.0:
            raise ValueError(f"mask_prob must be in (0, 1], got {self.mask_prob}")
        if not (math.isfinite(self.phi) and self.phi >= 0.0):
            raise ValueError(f"phi must be a finite number >= 0, got {self.phi}")
        if self.n_target_samples < 0:
            raise ValueError(f"n_target_samples must be >= 0, got {self.n_target_samples}")
        if self.target_samples == 0:
            raise ValueError("n_target_samples must be >= 1 when n_global is 0 (empty max in the target)")

    @property
    def target_samples(self) -> int:
        """Uniform actions in the critic target (``n_target_samples`` or n_global)."""
        return self.n_target_samples or self.n_global


def make_sampled_max_next_value(nets: Networks, config: RunConfig) -> NextValue:
    """Algorithm 4's target: max_i Q'_k(s', a_i) over ``target_samples`` uniform a_i, one
    value per critic."""

    settings = config.algo_settings

    def sampled_max(view: LearnerView, next_obs, key, hp):
        del hp
        actions = uniform_target_actions(key, settings.ensemble_size, next_obs.shape[0], settings.target_samples,
                                         nets.actor.action_size, nets.action_low, nets.action_high)
        return sampled_max_next_value(view.critic_target, next_obs, actions)

    return sampled_max


def make_ucb_actor_loss(nets: Networks, config: RunConfig):
    """a+ = argmax over the candidates of Q+ (Eq. 4)."""

    def optimism(q_best, hp):
        """The ensemble's std at a+, and the share phi * std / (|mean| + phi * std) of a+'s score
        that the bonus makes up (0: no optimism; 1: the bonus alone)."""
        std, mean = jnp.std(q_best, axis=0), jnp.mean(q_best, axis=0)
        bonus = hp.algo["phi"] * std
        return {"ucb_std": jnp.mean(std), "ucb_bonus_share": jnp.mean(bonus / jnp.maximum(jnp.abs(mean) + bonus, 1e-8))}

    return make_zeroth_order_actor_loss(nets, config, lambda q, hp: upper_confidence_bound(q, hp.algo["phi"]),
                                        at_best=optimism if config.diagnostics else None)


ZOSPI_UCB = register_algorithm(Algorithm(
    name="zospi_ucb",
    summary="zospi over the upper bound of a bootstrapped critic ensemble (Algorithm 4)",
    schedule=lambda config: Schedule(num_critics=config.algo_settings.ensemble_size,
                                     actor_every=config.algo_settings.actor_every,
                                     target_every=config.algo_settings.target_every,
                                     bootstrap_keep=lambda hp: hp.algo["mask_prob"]),
    make_actor_loss=make_ucb_actor_loss,
    make_next_value=make_sampled_max_next_value,
    settings=ZospiUcbSettings,
    traced=("local_std", "mask_prob", "phi"),
    diagnostics=ZEROTH_ORDER_DIAGNOSTICS + ("ucb_std", "ucb_bonus_share"),
    scored_actions=scored_candidates,
))
