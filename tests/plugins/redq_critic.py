"""A REDQ-like critic, from outside the package: N critics with LayerNorm, and a critic target
that takes the min over a random pair of the N target critics (Chen et al., 2021), on TD3's actor."""

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp

from zospi_jax.algos import Schedule, get_algorithm, register_algorithm
from zospi_jax.core.networks import apply_critics

N_CRITICS = 5


class LayerNormCritic(nn.Module):
    """Q(s, a): Dense, LayerNorm, ReLU per hidden layer, then a scalar."""

    hidden: tuple

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        for width in self.hidden:
            x = nn.relu(nn.LayerNorm()(nn.Dense(width)(x)))
        return nn.Dense(1)(x)[..., 0]


def random_pair_next_value(nets, config):
    def next_value(view, next_obs, key, hp):
        k_noise, k_pair = jax.random.split(key)
        action = nets.actor.apply(view.actor_target, next_obs)
        clip = hp.algo["target_noise_clip"] * nets.half_range                      # TD3's traced settings
        noise = jnp.clip(hp.algo["target_noise"] * nets.half_range * jax.random.normal(k_noise, action.shape), -clip, clip)
        action = jnp.clip(action + noise, nets.action_low, nets.action_high)
        q = apply_critics(nets.critic, view.critic_target, next_obs, action)           # [N, B]
        pair = jax.random.choice(k_pair, N_CRITICS, (2,), replace=False)
        return jnp.min(q[pair], axis=0)

    return next_value


REDQ = register_algorithm(dataclasses.replace(
    get_algorithm("td3"), name="redq_like", summary="TD3's actor on N LayerNorm critics, a random pair in the target",
    make_critic=lambda config: LayerNormCritic(tuple(config.critic_hidden)),
    make_next_value=random_pair_next_value,
    schedule=lambda config: Schedule(num_critics=N_CRITICS, actor_every=config.algo_settings.actor_every,
                                     target_every=config.algo_settings.target_every),
), replace=True)
