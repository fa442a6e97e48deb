"""SAC (Haarnoja et al. 2018, "Soft Actor-Critic"; 2019, "Soft Actor-Critic Algorithms and
Applications"): a tanh-squashed Gaussian actor, twin critics and an entropy temperature tuned to
a target entropy.

* Critic target: y = r + gamma * (1 - terminated) * (min_k Q'_k(s', a') - alpha * log pi(a'|s')),
  a' ~ pi(.|s') from the online actor (2019, Eq. 3 with the twin-critic min).
* Actor: minimise E[alpha * log pi(a|s) - min_k Q_k(s, a)], a = tanh(mean + std * eps) scaled
  into the box, reparameterised (2019, Eq. 7).
* Temperature: minimise -log(alpha) * (log pi(a|s) + target_entropy) (2019, Eq. 18, in log
  alpha as most implementations do); target_entropy defaults to -|A|. ``autotune=false`` keeps
  alpha fixed.
* Acting: a sample of the policy (exploration comes from its entropy: ``expl_noise`` and
  ``eps_uniform`` are not used); greedy evaluation and saved policies act with the tanh of the
  mean.
* Every update steps the critics, the actor and the temperature; the critics' targets are
  Polyak-averaged every update.

Its settings are ``Config.algo_kwargs`` (``--algo sac --algo-kwargs autotune=false alpha=0.1``);
the learning rates, gamma and tau are the shared ``actor_lr``, ``critic_lr``, ``gamma``, ``tau``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from zospi_jax.algos.base import LearnerView, Networks, RunConfig, Schedule
from zospi_jax.algos.registry import Algorithm, ExtraState, register_algorithm
from zospi_jax.core.networks import apply_critics, as_box

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
"""The range log std is squashed into (a tanh rescaled, as cleanrl's SAC does)."""


@dataclass(frozen=True)
class SacSettings:
    """SAC's own settings (``--algo-kwargs name=value``)."""

    autotune: bool = True
    """Tune the temperature alpha towards the target entropy; false keeps it at ``alpha``."""
    alpha: float = 0.2
    """The fixed temperature when autotune is false."""
    init_alpha: float = 1.0
    """The temperature a tuned run starts from."""
    target_entropy_per_dim: float = -1.0
    """The target entropy per action dimension: target entropy = this x |A| (default -|A|)."""
    alpha_lr: float = 3e-4
    """Adam learning rate of log alpha."""

    def __post_init__(self):
        for name in ("alpha", "init_alpha", "alpha_lr"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"setting {name} must be a positive finite number, got {value}")
        if not math.isfinite(self.target_entropy_per_dim):
            raise ValueError(f"setting target_entropy_per_dim must be finite, got {self.target_entropy_per_dim}")


class _Trunk(nn.Module):
    """The MLP's hidden layers and its mean layer; returns (mean, last hidden features)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x), x


class SquashedGaussianActor(nn.Module):
    """pi(.|s) = tanh(N(mean(s), std(s))) scaled into [low, high]; ``__call__`` is the greedy
    action (the tanh of the mean). The mean layer ends the ``MLP_0`` trunk, as in the
    deterministic actor, and log std is a second head on the trunk's last hidden layer."""

    hidden: Sequence[int]
    action_size: int
    action_low: float | tuple[float, ...] = -1.0
    action_high: float | tuple[float, ...] = 1.0

    def setup(self):
        self.trunk = _Trunk(self.hidden, self.action_size, name="MLP_0")
        self.log_std_head = nn.Dense(self.action_size, name="log_std")

    def distribution(self, obs):
        """(mean, log std) of the Gaussian before the tanh, each [..., A]."""
        mean, features = self.trunk(obs)
        raw = jnp.tanh(self.log_std_head(features))
        return mean, LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (raw + 1.0)

    def __call__(self, obs):
        mean, _ = self.distribution(obs)
        return self.scale(jnp.tanh(mean))

    def scale(self, unit):
        low, high = as_box(self.action_low), as_box(self.action_high)
        return low + (high - low) / 2.0 * (unit + 1.0)

    def sample(self, obs, key):
        """(action [..., A] in the box, log pi(action|s) [...]): reparameterised, with the tanh's
        and the box scaling's change of variables."""
        mean, log_std = self.distribution(obs)
        u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        gaussian = -0.5 * ((u - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2.0 * math.pi)
        log_tanh_jacobian = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))  # log(1 - tanh(u)^2)
        half = (as_box(self.action_high) - as_box(self.action_low)) / 2.0
        log_scale = jnp.broadcast_to(jnp.log(half), mean.shape[-1:])
        log_prob = jnp.sum(gaussian - log_tanh_jacobian, axis=-1) - jnp.sum(log_scale)
        return self.scale(jnp.tanh(u)), log_prob


def make_actor(config: RunConfig, action_size: int, action_low, action_high) -> SquashedGaussianActor:
    return SquashedGaussianActor(tuple(config.actor_hidden), action_size, action_low, action_high)


def _sample(nets: Networks, params, obs, key):
    return nets.actor.apply(params, obs, key, method=SquashedGaussianActor.sample)


def temperature(settings: SacSettings, extra) -> jax.Array:
    """alpha: exp(log alpha) of the tuned temperature, or the fixed one."""
    return jnp.exp(extra["log_alpha"]) if settings.autotune else jnp.asarray(settings.alpha, jnp.float32)


def make_next_value(nets: Networks, config: RunConfig):
    settings = config.algo_settings

    def soft_next_value(view: LearnerView, next_obs, key, hp):
        del hp
        next_action, log_prob = _sample(nets, view.actor, next_obs, key)
        q = jnp.min(apply_critics(nets.critic, view.critic_target, next_obs, next_action), axis=0)
        return q - temperature(settings, view.extra) * log_prob

    return soft_next_value


def make_actor_loss(nets: Networks, config: RunConfig):
    settings = config.algo_settings

    def sac_actor_loss(actor_params, view: LearnerView, obs, key, hp):
        del hp
        action, log_prob = _sample(nets, actor_params, obs, key)
        q = jnp.min(apply_critics(nets.critic, view.critic, obs, action), axis=0)
        alpha = jax.lax.stop_gradient(temperature(settings, view.extra))
        mean_log_prob = jax.lax.stop_gradient(jnp.mean(log_prob))
        return jnp.mean(alpha * log_prob - q), {"q": jnp.mean(q), "log_prob": mean_log_prob, "alpha": alpha,
                                                 "entropy": -mean_log_prob}

    return sac_actor_loss


def make_temperature(nets: Networks, config: RunConfig) -> ExtraState:
    """log alpha and its Adam state; stepped after every actor step on that step's mean log pi."""
    import optax  # here, as in base.default_optimizers: `zospi algos` imports the algorithms without it

    settings = config.algo_settings
    target_entropy = settings.target_entropy_per_dim * nets.actor.action_size
    optimizer = optax.adam(settings.alpha_lr)

    def init(key):
        del key
        log_alpha = jnp.asarray(math.log(settings.init_alpha), jnp.float32)
        return {"log_alpha": log_alpha, "opt": optimizer.init(log_alpha)}

    def update(extra, actor_aux, hp):
        del hp
        if not settings.autotune:
            return extra
        grad = -(actor_aux["log_prob"] + target_entropy)  # d/d(log alpha) of -log_alpha * (log pi + target)
        updates, opt = optimizer.update(grad, extra["opt"], extra["log_alpha"])
        return {"log_alpha": optax.apply_updates(extra["log_alpha"], updates), "opt": opt}

    return ExtraState(init, update)


def make_behaviour(nets: Networks, config: RunConfig):
    """Uniform during warm-up, else a sample of the policy."""
    del config

    def behaviour_action(key, actor_params, obs, hp, random_phase):
        del hp
        k_sample, k_uniform = jax.random.split(key)
        sampled, _ = _sample(nets, actor_params, obs, k_sample)
        uniform = jax.random.uniform(k_uniform, sampled.shape, minval=nets.action_low, maxval=nets.action_high)
        return jnp.where(random_phase, uniform, sampled)

    return behaviour_action


SAC = register_algorithm(Algorithm(
    name="sac",
    summary="soft actor-critic: squashed Gaussian actor, twin critics, tuned entropy temperature",
    schedule=lambda config: Schedule(num_critics=2, actor_target=False),  # its next action comes from pi itself
    make_actor_loss=make_actor_loss,
    make_next_value=make_next_value,
    make_actor=make_actor,
    make_behaviour=make_behaviour,
    make_extra=make_temperature,
    settings=SacSettings,
    diagnostics=("alpha", "entropy"),
))
