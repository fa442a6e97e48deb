"""ZOSPI-UCB (Sun et al. 2020, Section 5, Eq. 3-4, Algorithm 4): ZOSPI over the upper bound
Q+ = mean_k Q_k + phi * std_k Q_k of K bootstrapped critics.

Each critic learns from the transitions its Bernoulli(mask_prob) bootstrap mask keeps
(``zospi_jax.core.bootstrap``), towards its own target max_i Q'_k(s', a_i) over
``config.target_samples`` uniform actions; no target smoothing; the actor and the targets step
on every update.
"""

from __future__ import annotations

from zospi_jax.algos.base import LearnerView, Networks, NextValue, RunConfig, Schedule
from zospi_jax.algos.registry import Algorithm, register_algorithm
import jax.numpy as jnp

from zospi_jax.algos.zospi import (ZEROTH_ORDER_DIAGNOSTICS, make_zeroth_order_actor_loss, scored_candidates,
                                   validate_zeroth_order)
from zospi_jax.core.bootstrap import sampled_max_next_value, uniform_target_actions, upper_confidence_bound


def make_sampled_max_next_value(nets: Networks, config: RunConfig) -> NextValue:
    """Algorithm 4's target: max_i Q'_k(s', a_i) over ``config.target_samples`` uniform a_i, one
    value per critic."""

    def sampled_max(view: LearnerView, next_obs, key, hp):
        del hp
        actions = uniform_target_actions(key, config.ensemble_size, next_obs.shape[0], config.target_samples,
                                         nets.actor.action_size, nets.action_low, nets.action_high)
        return sampled_max_next_value(view.critic_target, next_obs, actions)

    return sampled_max


def make_ucb_actor_loss(nets: Networks, config: RunConfig):
    """a+ = argmax over the candidates of Q+ (Eq. 4)."""

    def optimism(q_best, hp):
        """The ensemble's std at a+, and the share phi * std / (|mean| + phi * std) of a+'s score
        that the bonus makes up (0: no optimism; 1: the bonus alone)."""
        std, mean = jnp.std(q_best, axis=0), jnp.mean(q_best, axis=0)
        bonus = hp.phi * std
        return {"ucb_std": jnp.mean(std), "ucb_bonus_share": jnp.mean(bonus / jnp.maximum(jnp.abs(mean) + bonus, 1e-8))}

    return make_zeroth_order_actor_loss(nets, config, lambda q, hp: upper_confidence_bound(q, hp.phi),
                                        at_best=optimism if config.diagnostics else None)


def validate(config: RunConfig) -> None:
    validate_zeroth_order(config)
    if config.ensemble_size < 2:
        raise ValueError(f"ensemble_size must be >= 2 for algo=zospi_ucb (std over one critic is 0), got {config.ensemble_size}")
    if config.target_samples == 0:
        raise ValueError("n_target_samples must be >= 1 for algo=zospi_ucb when n_global is 0 (empty max in the target)")


ZOSPI_UCB = register_algorithm(Algorithm(
    name="zospi_ucb",
    summary="zospi over the upper bound of a bootstrapped critic ensemble (Algorithm 4)",
    schedule=lambda config: Schedule(num_critics=config.ensemble_size, bootstrap_masks=True),
    make_actor_loss=make_ucb_actor_loss,
    make_next_value=make_sampled_max_next_value,
    validate=validate,
    diagnostics=ZEROTH_ORDER_DIAGNOSTICS + ("ucb_std", "ucb_bonus_share"),
    scored_actions=scored_candidates,
))
