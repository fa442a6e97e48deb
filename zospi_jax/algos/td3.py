"""TD3 (Fujimoto et al. 2018) and DDPG (Lillicrap et al. 2016): the deterministic policy
gradient through the first critic.

| algo | critics | target smoothing | actor step every (``actor_every``) | target update every (``target_every``) |
|------|---------|------------------|------------------------------------|----------------------------------------|
| td3  | 2       | yes              | 2 updates                          | 2 updates                              |
| ddpg | 1       | no               | 1 update                           | 1 update                               |

Both schedules are settings (``--algo-kwargs actor_every=1``, ``--actor-every 1``), so that a
comparison can match actor steps and target updates as well as critic updates.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from zospi_jax.algos.base import (SMOOTHING_TRACED, ActorLoss, LearnerView, Networks, RunConfig, Schedule,
                                  TargetSmoothing, check_update_schedule, make_policy_next_value)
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


@dataclass(frozen=True)
class Td3Settings(TargetSmoothing):
    """TD3's target smoothing (traced) and its schedule: its delayed policy updates (Fujimoto et
    al.'s d = 2)."""

    actor_every: int = 2
    """The actor steps on every ``actor_every``-th critic update."""
    target_every: int = 2
    """The target networks are Polyak-averaged on every ``target_every``-th critic update."""

    def __post_init__(self):
        super().__post_init__()
        check_update_schedule(self)


@dataclass(frozen=True)
class DdpgSettings:
    """DDPG's schedule: everything on every update."""

    actor_every: int = 1
    """The actor steps on every ``actor_every``-th critic update."""
    target_every: int = 1
    """The target networks are Polyak-averaged on every ``target_every``-th critic update."""

    def __post_init__(self):
        check_update_schedule(self)


def schedule_of(num_critics: int):
    """``(config) -> Schedule`` with ``num_critics`` critics and the algorithm's own
    ``actor_every`` and ``target_every``."""
    def schedule(config: RunConfig) -> Schedule:
        settings = config.algo_settings
        return Schedule(num_critics=num_critics, actor_every=settings.actor_every, target_every=settings.target_every)
    return schedule


TD3 = register_algorithm(Algorithm(
    name="td3",
    summary="deterministic policy gradient, twin critics, target smoothing, delayed updates",
    schedule=schedule_of(2),
    make_actor_loss=make_dpg_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=True),
    settings=Td3Settings,
    older_settings={"policy_delay": ("actor_every", "target_every")},
    traced=SMOOTHING_TRACED,
    diagnostics=("actor_q", "q_gap"),
))

DDPG = register_algorithm(Algorithm(
    name="ddpg",
    summary="deterministic policy gradient, one critic, no smoothing",
    schedule=schedule_of(1),
    make_actor_loss=make_dpg_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=False),
    settings=DdpgSettings,
    diagnostics=("actor_q",),
))
