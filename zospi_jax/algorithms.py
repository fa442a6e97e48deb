"""ZOSPI, TD3 and DDPG side by side: same critic, same trainer; they differ only here.

| algo  | critics | target smoothing | actor step every | target update every | policy improvement |
|-------|---------|------------------|------------------|---------------------|--------------------|
| zospi | 2       | yes              | 1 update         | policy_delay        | regress pi(s) onto argmax_a Q over sampled actions (Eq. 2) |
| td3   | 2       | yes              | policy_delay     | policy_delay        | deterministic policy gradient through Q1 |
| ddpg  | 1       | no               | 1 update         | 1 update            | deterministic policy gradient through Q1 |

The critic loss (below) is shared: y = r + gamma * (1 - terminated) * min_k Q'_k(s', a'),
with a' = pi'(s') (+ clipped noise when smoothing). ``terminated`` excludes time-limit
truncation, so the target bootstraps through a time limit from the true final observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import flax.struct
import jax
import jax.numpy as jnp

from zospi_jax.config import Config, HyperParams
from zospi_jax.networks import Actor, Critic, Params, apply_critics
from zospi_jax.sampling import zeroth_order_targets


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


@dataclass(frozen=True)
class Networks:
    actor: Actor
    critic: Critic
    action_low: float
    action_high: float

    @property
    def half_range(self) -> float:
        return (self.action_high - self.action_low) / 2.0


ActorLoss = Callable[..., tuple[jax.Array, jax.Array]]


# --- the shared critic loss -------------------------------------------------------------------
def make_critic_loss(nets: Networks, *, target_smoothing: bool):
    def critic_loss(critic_params: Params, critic_target: Params, actor_target: Params,
                    batch: Transition, key: jax.Array, hp: HyperParams):
        next_action = nets.actor.apply(actor_target, batch.next_obs)
        if target_smoothing:
            clip = hp.target_noise_clip * nets.half_range
            noise = hp.target_noise * nets.half_range * jax.random.normal(key, next_action.shape)
            next_action = jnp.clip(next_action + jnp.clip(noise, -clip, clip),
                                   nets.action_low, nets.action_high)
        next_q = jnp.min(apply_critics(nets.critic, critic_target, batch.next_obs, next_action), axis=0)
        target = batch.reward + hp.gamma * (1.0 - batch.terminated) * next_q
        q = apply_critics(nets.critic, critic_params, batch.obs, batch.action)  # [K, B]
        loss = jnp.sum(jnp.mean((q - jax.lax.stop_gradient(target)) ** 2, axis=1))
        return loss, jnp.mean(q)

    return critic_loss


# --- policy improvement 1: deterministic policy gradient (TD3, DDPG) ----------------------------
def make_dpg_actor_loss(nets: Networks, config: Config) -> ActorLoss:
    def dpg_actor_loss(actor_params, critic_params, obs, key, hp):
        del key, hp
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
    def zospi_actor_loss(actor_params, critic_params, obs, key, hp):
        current = nets.actor.apply(actor_params, obs)

        # Scoring is the hot spot (batch x candidates rows): evaluate only the members used.
        scoring_params = (jax.tree.map(lambda p: p[:1], critic_params)
                          if config.zo_score == "first" else critic_params)

        def score(o, a):
            return reduce_scores(apply_critics(nets.critic, scoring_params, o, a), config.zo_score)

        best, best_q = zeroth_order_targets(
            key, obs, jax.lax.stop_gradient(current), score,
            n_local=config.n_local, n_global=config.n_global, local_std=hp.local_std,
            local_dist=config.local_dist, action_low=nets.action_low, action_high=nets.action_high,
        )
        loss = jnp.mean(jnp.sum((current - best) ** 2, axis=-1))
        return loss, jnp.mean(best_q)

    return zospi_actor_loss


# --- the table -------------------------------------------------------------------------------
@dataclass(frozen=True)
class AlgorithmSpec:
    num_critics: int
    target_smoothing: bool
    actor_every: int
    target_every: int
    make_actor_loss: Callable[[Networks, Config], ActorLoss]


def algorithm_spec(config: Config) -> AlgorithmSpec:
    d = config.policy_delay
    return {
        "zospi": AlgorithmSpec(2, True, 1, d, make_zospi_actor_loss),
        "td3": AlgorithmSpec(2, True, d, d, make_dpg_actor_loss),
        "ddpg": AlgorithmSpec(1, False, 1, 1, make_dpg_actor_loss),
    }[config.algo]
