"""ZOSPI (Sun et al. 2020, Algorithm 1): regress pi(s) onto a+, the best of sampled actions
scored by the critic (Eq. 2).

Twin critics with TD3's clipped target smoothing; the actor steps on every update (the authors'
code) and the targets every ``policy_delay`` updates. The switches ``zo_critic``, ``zo_center``,
``zo_mask``, ``global_range``, ``clip_candidates`` and ``zo_search`` (the paper's Algorithm 3
with ``refine``) choose how a+ is found and which states count; ``zospi_jax.sampling`` holds
the search itself. ``make_zeroth_order_actor_loss`` is shared with ZOSPI-UCB, which ranks the
candidates by an upper bound instead.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from zospi_jax.algos.base import ActorLoss, LearnerView, Networks, RunConfig, Schedule, make_policy_next_value
from zospi_jax.algos.registry import Algorithm, register_algorithm
from zospi_jax.networks import score_candidates
from zospi_jax.sampling import zeroth_order_search


def reduce_scores(q: jax.Array, how: str) -> jax.Array:
    """Critic values [K, N] -> one score per candidate [N]."""
    if how == "first":
        return q[0]
    if how == "min":
        return jnp.min(q, axis=0)
    if how == "mean":
        return jnp.mean(q, axis=0)
    raise ValueError(f"unknown zo_score {how!r}")


def make_zeroth_order_actor_loss(nets: Networks, config: RunConfig, reduce: Callable[[jax.Array, object], jax.Array],
                                 first_member_only: bool = False) -> ActorLoss:
    """The L2 regression of pi(s) onto a+ (Eq. 2), where a+ maximises ``reduce(Q [K, ...], hp)``
    over the candidates. ``first_member_only``: score with the first critic alone (the rest
    are not evaluated: scoring is the hot spot, batch x candidates rows)."""

    def zospi_actor_loss(actor_params, view: LearnerView, obs, key, hp):
        current = nets.actor.apply(actor_params, obs)
        centre = nets.actor.apply(view.actor_target, obs) if config.zo_center == "target" else current
        critic_params = view.critic_target if config.zo_critic == "target" else view.critic
        scoring_params = jax.tree.map(lambda p: p[:1], critic_params) if first_member_only else critic_params

        def score(o, candidates):
            return reduce(score_candidates(config.score_dtype, scoring_params, o, candidates), hp)

        refine = dict(steps=config.refine_steps, n_samples=config.n_refine, scale=config.refine_scale,
                      step_size=config.refine_step)
        found = zeroth_order_search(
            key, obs, jax.lax.stop_gradient(centre), score,
            search=config.zo_search, refine=refine,
            n_local=config.n_local, n_global=config.n_global, local_std=hp.local_std,
            local_dist=config.local_dist, action_low=nets.action_low, action_high=nets.action_high,
            global_range=config.global_half_width(nets.actor.action_size),
            clip_global=config.clip_candidates,
        )
        errors = jnp.sum((current - found.action) ** 2, axis=-1)
        if config.zo_mask:
            improved = (found.score > found.centre_score).astype(errors.dtype)
            loss = jnp.sum(improved * errors) / jnp.maximum(jnp.sum(improved), 1.0)
        else:
            loss = jnp.mean(errors)
        return loss, {"q": jnp.mean(found.score)}

    return zospi_actor_loss


def validate_zeroth_order(config: RunConfig) -> None:
    """The zeroth-order step needs candidates, and ``refine`` needs global ones."""
    if config.n_local + config.n_global == 0:
        raise ValueError(f"n_local + n_global must be >= 1 for algo={config.algo} (zero candidates to search)")
    if config.zo_search == "refine" and config.n_global == 0:
        raise ValueError("n_global must be >= 1 for zo_search=refine (no global samples to refine)")


def scored_candidates(config: RunConfig) -> int:
    """Candidates each critic scores per state: pi(s), the local and the global samples (and,
    with ``refine``, the refinement samples of every global one)."""
    refined = config.n_global * config.n_refine * config.refine_steps if config.zo_search == "refine" else 0
    return config.num_candidates + refined


def make_actor_loss(nets: Networks, config: RunConfig) -> ActorLoss:
    return make_zeroth_order_actor_loss(nets, config, lambda q, hp: reduce_scores(q, config.zo_score),
                                        first_member_only=config.zo_score == "first")


ZOSPI = register_algorithm(Algorithm(
    name="zospi",
    summary="zeroth-order regression of pi(s) onto the best sampled action (Algorithm 1)",
    schedule=lambda config: Schedule(num_critics=2, actor_every=1, target_every=config.policy_delay),
    make_actor_loss=make_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=True),
    validate=validate_zeroth_order,
    scored_actions=scored_candidates,
))
