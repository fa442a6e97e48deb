"""What every algorithm is built from: the stored transition, the networks, the view of the
learner's state that losses read, the shared critic loss and the deterministic-policy pieces.

An algorithm (``zospi_jax.algos.registry.Algorithm``) supplies closures over ``Networks`` and the
run's config; the trainer (``zospi_jax.trainer``) calls them inside one jitted update:

* ``next_value(view, next_obs, key, hp) -> [B] or [K, B]``: what the critic target bootstraps
  from (one value shared by all critics, or one per critic);
* ``actor_loss(actor_params, view, obs, key, hp) -> (loss, aux)``: the policy-improvement
  step, differentiated in ``actor_params``; ``aux`` is a dict of scalars or arrays the
  algorithm's own state update may read.

Nothing here imports the run's config: algorithms read its fields, so the config can find them
through the registry without an import cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp

from zospi_jax.core.bootstrap import masked_ensemble_loss
from zospi_jax.core.networks import Actor, Critic, Params, apply_critics

RunConfig = Any
"""A ``zospi_jax.config.Config`` (algorithms only read its fields)."""
Traced = Any
"""A ``zospi_jax.config.HyperParams``: the traced floats (learning rates, noise scales, ...; an
algorithm's own traced settings in ``hp.algo[name]``)."""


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
    """[K] bootstrap mask drawn at insertion (algorithms whose schedule asks for masks)."""


@dataclass(frozen=True)
class Networks:
    actor: Any
    """A flax module whose ``apply(params, obs)`` is the greedy action in the box."""
    critic: Critic
    action_low: float | jax.Array
    """The box's lower end: a float, or [A] per dimension (``networks.as_box``)."""
    action_high: float | jax.Array

    @property
    def half_range(self) -> float | jax.Array:
        return (self.action_high - self.action_low) / 2.0


class LearnerView(NamedTuple):
    """What the losses may read besides the parameters they differentiate."""

    actor: Params
    """The online actor (before this update's actor step)."""
    actor_target: Params
    critic: Params
    """The online critics: before this update's critic step in ``next_value``, after it in
    ``actor_loss``."""
    critic_target: Params
    extra: Any
    """The algorithm's own state (``Algorithm.extra``), or None."""


@dataclass(frozen=True)
class Schedule:
    """How often each part of an update runs, and what the critic ensemble is."""

    num_critics: int
    actor_every: int = 1
    """The actor steps on every ``actor_every``-th update."""
    target_every: int = 1
    """The target networks are Polyak-averaged on every ``target_every``-th update."""
    bootstrap_keep: Callable[[Any], jax.Array] | None = None
    """``(hp) -> p``: draw a [num_critics] Bernoulli(p) bootstrap mask per transition at
    insertion, p read from the traced values (``hp.algo["mask_prob"]``, say); None: no masks."""
    actor_target: bool = True
    """Whether the algorithm reads a target actor (TD3's pi'(s')); False: only the critics'
    targets are Polyak-averaged (SAC's next action comes from the online actor)."""

    @property
    def bootstrap_masks(self) -> bool:
        return self.bootstrap_keep is not None


@dataclass(frozen=True)
class TargetSmoothing:
    """TD3's target policy smoothing (Fujimoto et al. 2018): clipped Gaussian noise on pi'(s') in
    the critic target. The settings of the algorithms whose target smooths (``make_policy_next_value``
    with ``smoothing=True`` reads them as ``hp.algo[...]``: declare both ``traced``)."""

    target_noise: float = 0.2
    """Std of the target smoothing noise, as a fraction of the action half-range (traced)."""
    target_noise_clip: float = 0.5
    """Clip of the target smoothing noise, as a fraction of the action half-range (traced)."""

    def __post_init__(self):
        check_target_smoothing(self)
        next_post_init(super())


def next_post_init(parent: Any) -> None:
    """Runs the next ``__post_init__`` in the method order, if any (``next_post_init(super())``):
    so that settings classes combine (``class Mine(TargetSmoothing, CandidateSettings)``) and each
    one's checks run once."""
    post_init = getattr(parent, "__post_init__", None)
    if post_init is not None:
        post_init()


SMOOTHING_TRACED = ("target_noise", "target_noise_clip")
"""The traced settings of ``TargetSmoothing``."""


def check_target_smoothing(settings: Any) -> None:
    """Raises ``ValueError`` unless the settings' target noise and its clip are finite and >= 0."""
    for name in SMOOTHING_TRACED:
        value = getattr(settings, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value}")


def check_update_schedule(settings: Any) -> None:
    """Raises ``ValueError`` unless the settings' ``actor_every`` and ``target_every`` (how often,
    in critic updates, the actor steps and the target networks are Polyak-averaged) are positive
    integers. Every algorithm with an actor step and targets declares the two among its own
    settings, with its own defaults."""
    for name in ("actor_every", "target_every"):
        value = getattr(settings, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer (a number of critic updates), got {value!r}")


ActorLoss = Callable[[Params, LearnerView, jax.Array, jax.Array, Traced], tuple[jax.Array, dict]]
NextValue = Callable[[LearnerView, jax.Array, jax.Array, Traced], jax.Array]


def make_critic_loss(nets: Networks, next_value: NextValue):
    """The shared critic loss: y = r + gamma * (1 - terminated) * next value; each critic's
    squared error summed over critics (averaged over the transitions its bootstrap mask keeps
    when the batch has masks). ``terminated`` excludes time-limit truncation, so the target
    bootstraps through a time limit from the true final observation."""

    def critic_loss(critic_params: Params, view: LearnerView, batch: Transition, key: jax.Array, hp: Traced):
        next_q = next_value(view, batch.next_obs, key, hp)
        target = batch.reward + hp.gamma * (1.0 - batch.terminated) * next_q
        q = apply_critics(nets.critic, critic_params, batch.obs, batch.action)  # [K, B]
        if batch.mask is None:
            loss = jnp.sum(jnp.mean((q - jax.lax.stop_gradient(target)) ** 2, axis=1))
        else:
            loss = masked_ensemble_loss(q, target, batch.mask.T)
        return loss, jnp.mean(q)

    return critic_loss


def make_policy_next_value(nets: Networks, smoothing: bool, act: Callable | None = None) -> NextValue:
    """min_k Q'_k(s', pi'(s')), with TD3's clipped smoothing noise when ``smoothing`` (the noise
    and its clip are the algorithm's traced settings ``target_noise`` and ``target_noise_clip``:
    ``TargetSmoothing``); ``act(params, obs)`` gives pi'(s') (default: the target actor's ``apply``)."""
    act = act or nets.actor.apply

    def policy_next_value(view: LearnerView, next_obs, key, hp):
        next_action = act(view.actor_target, next_obs)
        if smoothing:
            missing = [n for n in SMOOTHING_TRACED if n not in hp.algo]
            if missing:
                raise ValueError(f"a smoothed target reads the traced settings {', '.join(missing)}: the "
                                 "algorithm's settings extend algos.TargetSmoothing, and its traced names them")
            clip = hp.algo["target_noise_clip"] * nets.half_range
            noise = hp.algo["target_noise"] * nets.half_range * jax.random.normal(key, next_action.shape)
            next_action = jnp.clip(next_action + jnp.clip(noise, -clip, clip), nets.action_low, nets.action_high)
        return jnp.min(apply_critics(nets.critic, view.critic_target, next_obs, next_action), axis=0)

    return policy_next_value


def default_critic(config: RunConfig) -> Critic:
    """One critic member: the MLP of ``config.critic_hidden`` on (s, a) (``networks.Critic``); the
    trainer stacks ``Schedule.num_critics`` of them."""
    return Critic(tuple(config.critic_hidden))


def default_optimizers(config: RunConfig):
    """(actor's, critics') optax transforms before the learning rate: Adam's moment estimates.
    The trainer scales their output by ``-actor_lr`` and ``-critic_lr`` (traced), so an algorithm's
    own transforms are swept like the built-ins' learning rates."""
    import optax

    del config
    return optax.scale_by_adam(), optax.scale_by_adam()


def deterministic_actor(config: RunConfig, action_size: int, action_low, action_high) -> Actor:
    """The deterministic tanh-squashed MLP actor (``networks.Actor``) of ``config.actor_hidden``."""
    return Actor(tuple(config.actor_hidden), action_size, action_low, action_high)


def make_noisy_behaviour(nets: Networks, config: RunConfig):
    """``(key, actor_params, obs, hp, random_phase) -> actions``: uniform during warm-up and with
    probability ``eps_uniform``, else the actor's action plus Gaussian noise of std
    ``expl_noise`` x the half-range, clipped to the box."""
    del config
    low, high = nets.action_low, nets.action_high

    def behaviour_action(key, actor_params, obs, hp, random_phase):
        k_noise, k_uniform, k_choice = jax.random.split(key, 3)
        greedy = nets.actor.apply(actor_params, obs)
        noisy = greedy + hp.expl_noise * nets.half_range * jax.random.normal(k_noise, greedy.shape)
        uniform = jax.random.uniform(k_uniform, greedy.shape, minval=low, maxval=high)
        use_uniform = random_phase | jax.random.bernoulli(k_choice, hp.eps_uniform, (obs.shape[0], 1))
        return jnp.where(use_uniform, uniform, jnp.clip(noisy, low, high))

    return behaviour_action
