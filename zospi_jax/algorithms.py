"""ZOSPI, TD3 and DDPG side by side: same critic, same trainer; they differ only here.

| algo  | critics | target smoothing | actor step every | target update every | policy improvement |
|-------|---------|------------------|------------------|---------------------|--------------------|
| zospi | 2       | yes              | 1 update         | policy_delay        | regress pi(s) onto argmax_a Q over sampled actions (Eq. 2) |
| td3   | 2       | yes              | policy_delay     | policy_delay        | deterministic policy gradient through Q1 |
| ddpg  | 1       | no               | 1 update         | 1 update            | deterministic policy gradient through Q1 |
| zospi_ucb | K, bootstrapped | n/a      | 1 update         | 1 update            | regress pi(s) onto argmax_a Q+ (Eq. 3-4, Algorithm 4) |

The critic loss (below) is shared: y = r + gamma * (1 - terminated) * next value, where the
spec's ``make_next_value`` hook gives the next value. zospi/td3/ddpg: min_k Q'_k(s', a'), with
a' = pi'(s') (+ clipped noise when smoothing). zospi_ucb: max_i Q'_k(s', a_i) over uniform
a_i, one value per critic, and each critic's error is averaged over the transitions its
bootstrap mask keeps (``zospi_jax.bootstrap``). ``terminated`` excludes time-limit
truncation, so the target bootstraps through a time limit from the true final observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import flax.struct
import jax
import jax.numpy as jnp

from zospi_jax.bootstrap import (masked_ensemble_loss, sampled_max_next_value, uniform_target_actions,
                                 upper_confidence_bound)
from zospi_jax.config import Config, HyperParams
from zospi_jax.networks import Actor, Critic, Params, apply_critics, score_candidates
from zospi_jax.sampling import zeroth_order_search


@flax.struct.dataclass
class Transition:
    """One environment step as stored in the replay buffer."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    """The TRUE next observation (before any auto-reset)."""
    terminated: jax.Array
    """1.0 when the episode ended by termination; 0.0 when it went on or was truncated."""
    mask: jax.Array | None = None
    """[K] bootstrap mask drawn at insertion (zospi_ucb); None for the other algorithms."""


@dataclass(frozen=True)
class Networks:
    actor: Actor
    critic: Critic
    action_low: float | jax.Array
    """The box's lower end: a float, or [A] per dimension (``networks.as_box``)."""
    action_high: float | jax.Array

    @property
    def half_range(self) -> float | jax.Array:
        return (self.action_high - self.action_low) / 2.0


ActorLoss = Callable[..., tuple[jax.Array, jax.Array]]
NextValue = Callable[[Params, Params, jax.Array, jax.Array, HyperParams], jax.Array]
"""(critic_target, actor_target, next_obs [B, O], key, hp) -> [B] (shared by all critics) or
[K, B] (one per critic): the value the critic target bootstraps from."""


# --- next values: the hook that differs between critic targets ---------------------------------
def make_policy_next_value(nets: Networks, config: Config, spec: "AlgorithmSpec") -> NextValue:
    """min_k Q'_k(s', pi'(s')), with TD3's clipped smoothing noise when the spec asks for it."""
    del config

    def policy_next_value(critic_target, actor_target, next_obs, key, hp):
        next_action = nets.actor.apply(actor_target, next_obs)
        if spec.target_smoothing:
            clip = hp.target_noise_clip * nets.half_range
            noise = hp.target_noise * nets.half_range * jax.random.normal(key, next_action.shape)
            next_action = jnp.clip(next_action + jnp.clip(noise, -clip, clip),
                                   nets.action_low, nets.action_high)
        return jnp.min(apply_critics(nets.critic, critic_target, next_obs, next_action), axis=0)

    return policy_next_value


def make_sampled_max_next_value(nets: Networks, config: Config, spec: "AlgorithmSpec") -> NextValue:
    """Algorithm 4's target: max_i Q'_k(s', a_i) over ``config.target_samples`` uniform a_i."""

    def sampled_max(critic_target, actor_target, next_obs, key, hp):
        del actor_target, hp
        actions = uniform_target_actions(key, spec.num_critics, next_obs.shape[0], config.target_samples,
                                         nets.actor.action_size, nets.action_low, nets.action_high)
        return sampled_max_next_value(critic_target, next_obs, actions)

    return sampled_max


# --- the shared critic loss -------------------------------------------------------------------
def make_critic_loss(nets: Networks, next_value: NextValue):
    def critic_loss(critic_params: Params, critic_target: Params, actor_target: Params,
                    batch: Transition, key: jax.Array, hp: HyperParams):
        next_q = next_value(critic_target, actor_target, batch.next_obs, key, hp)
        target = batch.reward + hp.gamma * (1.0 - batch.terminated) * next_q
        q = apply_critics(nets.critic, critic_params, batch.obs, batch.action)  # [K, B]
        if batch.mask is None:
            loss = jnp.sum(jnp.mean((q - jax.lax.stop_gradient(target)) ** 2, axis=1))
        else:
            loss = masked_ensemble_loss(q, target, batch.mask.T)
        return loss, jnp.mean(q)

    return critic_loss


# --- policy improvement 1: deterministic policy gradient (TD3, DDPG) ----------------------------
def make_dpg_actor_loss(nets: Networks, config: Config) -> ActorLoss:
    def dpg_actor_loss(actor_params, critic_params, obs, key, hp, actor_target=None, critic_target=None):
        del key, hp, actor_target, critic_target
        first_critic = jax.tree.map(lambda p: p[0], critic_params)
        q = nets.critic.apply(first_critic, obs, nets.actor.apply(actor_params, obs))
        return -jnp.mean(q), jnp.mean(q)

    return dpg_actor_loss


# --- policy improvement 2: zeroth-order supervised regression (ZOSPI, Algorithm 1) ------------
def reduce_scores(q: jax.Array, how: str) -> jax.Array:
    """Critic values [K, N] -> one score per candidate [N]."""
    if how == "first":
        return q[0]
    if how == "min":
        return jnp.min(q, axis=0)
    if how == "mean":
        return jnp.mean(q, axis=0)
    raise ValueError(f"unknown zo_score {how!r}")


def make_zospi_actor_loss(nets: Networks, config: Config) -> ActorLoss:
    return _make_zeroth_order_actor_loss(nets, config, lambda q, hp: reduce_scores(q, config.zo_score),
                                         first_member_only=config.zo_score == "first")


def make_ucb_actor_loss(nets: Networks, config: Config) -> ActorLoss:
    """ZOSPI-UCB (Algorithm 4): a+ = argmax over the candidates of Q+ (Eq. 4)."""
    return _make_zeroth_order_actor_loss(nets, config, lambda q, hp: upper_confidence_bound(q, hp.phi))


def _make_zeroth_order_actor_loss(nets: Networks, config: Config,
                                  reduce: Callable[[jax.Array, HyperParams], jax.Array],
                                  first_member_only: bool = False) -> ActorLoss:
    def zospi_actor_loss(actor_params, critic_params, obs, key, hp, actor_target=None, critic_target=None):
        """The L2 regression of pi(s) onto a+ (Eq. 2); the switches zo_critic, zo_center,
        zo_mask, global_range, clip_candidates and zo_search choose how a+ is found and which
        states count. ``actor_target``/``critic_target`` are needed only by the target switches."""
        current = nets.actor.apply(actor_params, obs)
        if config.zo_center == "target":
            _require(actor_target, "zo_center=target")
            centre = nets.actor.apply(actor_target, obs)
        else:
            centre = current
        if config.zo_critic == "target":
            _require(critic_target, "zo_critic=target")
            critic_params = critic_target

        # Scoring is the hot spot (batch x candidates rows): evaluate only the members used.
        scoring_params = (jax.tree.map(lambda p: p[:1], critic_params)
                          if first_member_only else critic_params)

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
        return loss, jnp.mean(found.score)

    return zospi_actor_loss


def _require(params, switch: str) -> None:
    if params is None:
        raise ValueError(f"{switch} needs the target parameters: call the actor loss with actor_target and critic_target")


# --- the table -------------------------------------------------------------------------------
@dataclass(frozen=True)
class AlgorithmSpec:
    num_critics: int
    target_smoothing: bool
    actor_every: int
    target_every: int
    make_actor_loss: Callable[[Networks, Config], ActorLoss]
    make_next_value: Callable[[Networks, Config, "AlgorithmSpec"], NextValue] = make_policy_next_value
    """Builds the critic target's next value (see ``NextValue``)."""
    bootstrap_masks: bool = False
    """Draw a [num_critics] Bernoulli(mask_prob) mask per transition at insertion."""


def algorithm_spec(config: Config) -> AlgorithmSpec:
    d = config.policy_delay
    return {
        "zospi": AlgorithmSpec(2, True, 1, d, make_zospi_actor_loss),
        "td3": AlgorithmSpec(2, True, d, d, make_dpg_actor_loss),
        "ddpg": AlgorithmSpec(1, False, 1, 1, make_dpg_actor_loss),
        "zospi_ucb": AlgorithmSpec(config.ensemble_size, False, 1, 1, make_ucb_actor_loss,
                                   make_sampled_max_next_value, bootstrap_masks=True),
    }[config.algo]
