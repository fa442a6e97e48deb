"""TD3 (Fujimoto et al. 2018) and DDPG (Lillicrap et al. 2016): the deterministic policy
gradient through the first critic.

| algo | critics | target smoothing | actor step every | target update every |
|------|---------|------------------|------------------|---------------------|
| td3  | 2       | yes              | policy_delay     | policy_delay        |
| ddpg | 1       | no               | 1 update         | 1 update            |
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zospi_jax.algos.base import ActorLoss, LearnerView, Networks, RunConfig, Schedule, make_policy_next_value
from zospi_jax.algos.registry import Algorithm, register_algorithm


def make_dpg_actor_loss(nets: Networks, config: RunConfig) -> ActorLoss:
    """-Q_1(s, pi(s)) averaged over the batch, differentiated through the actor. Diagnostics:
    ``actor_q`` (that Q) and, with twin critics, ``q_gap`` = mean |Q_1 - Q_2| at pi(s)."""

    def dpg_actor_loss(actor_params, view: LearnerView, obs, key, hp):
        del key, hp
        action = nets.actor.apply(actor_params, obs)
        q = nets.critic.apply(jax.tree.map(lambda p: p[0], view.critic), obs, action)
        aux = {"q": jnp.mean(q), "actor_q": jax.lax.stop_gradient(jnp.mean(q))}
        if config.diagnostics and jax.tree.leaves(view.critic)[0].shape[0] > 1:
            second = nets.critic.apply(jax.tree.map(lambda p: p[1], view.critic), obs, jax.lax.stop_gradient(action))
            aux["q_gap"] = jax.lax.stop_gradient(jnp.mean(jnp.abs(q - second)))
        return -jnp.mean(q), aux

    return dpg_actor_loss


TD3 = register_algorithm(Algorithm(
    name="td3",
    summary="deterministic policy gradient, twin critics, target smoothing, delayed updates",
    schedule=lambda config: Schedule(num_critics=2, actor_every=config.policy_delay, target_every=config.policy_delay),
    make_actor_loss=make_dpg_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=True),
    diagnostics=("actor_q", "q_gap"),
))

DDPG = register_algorithm(Algorithm(
    name="ddpg",
    summary="deterministic policy gradient, one critic, no smoothing",
    schedule=lambda config: Schedule(num_critics=1),
    make_actor_loss=make_dpg_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=False),
    diagnostics=("actor_q",),
))
