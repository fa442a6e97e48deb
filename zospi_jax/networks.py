"""Actor and critic networks; a critic ensemble is ONE critic vmapped over stacked params.

The twin critics of TD3 (K=2), DDPG's single critic (K=1) and ZOSPI-UCB's bootstrapped
ensemble (K>2) are the same code: parameters carry a leading axis of size K and
``apply_critics`` evaluates all members in one vmapped call.
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = Any
PRNGKey = jax.Array


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


class Actor(nn.Module):
    """Deterministic policy: MLP -> tanh -> scaled into the action box [low, high]."""

    hidden: Sequence[int]
    action_size: int
    action_low: float = -1.0
    action_high: float = 1.0

    @nn.compact
    def __call__(self, obs):
        raw = jnp.tanh(MLP(self.hidden, self.action_size)(obs))
        half = (self.action_high - self.action_low) / 2.0
        return self.action_low + half * (raw + 1.0)


class Critic(nn.Module):
    """Q(s, a): MLP on the concatenated observation and action, scalar output."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        return MLP(self.hidden, 1)(jnp.concatenate([obs, action], axis=-1))[..., 0]


def init_critics(critic: Critic, key: PRNGKey, num_critics: int, obs, action) -> Params:
    """Independently initialised members stacked on a leading axis of size ``num_critics``."""
    keys = jax.random.split(key, num_critics)
    return jax.vmap(critic.init, in_axes=(0, None, None))(keys, obs, action)


def apply_critics(critic: Critic, params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """All K members on the same inputs: obs [..., O], action [..., A] -> Q [K, ...]."""
    return jax.vmap(critic.apply, in_axes=(0, None, None))(params, obs, action)


def low_precision_hidden(params: Params, dtype) -> Params:
    """Critic (or ensemble) params with every Dense layer but the LAST cast to ``dtype``.

    Flax's ``Dense`` computes in the promoted type of its input and kernel, so with these
    params and ``dtype`` inputs the hidden layers run in ``dtype`` and the output layer, whose
    params stay float32, in float32: the Q values keep float32's resolution for ranking.
    """
    layers = params["params"]["MLP_0"]
    last = max(layers, key=lambda name: int(name.rsplit("_", 1)[1]))
    cast = {name: (layer if name == last else jax.tree.map(lambda p: p.astype(dtype), layer))
            for name, layer in layers.items()}
    return {**params, "params": {**params["params"], "MLP_0": cast}}


def apply_critics_in(dtype, critic: Critic, params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """``apply_critics`` with the hidden layers computed in ``dtype``; Q is returned in float32.

    float32 is plain ``apply_critics``. A lower ``dtype`` casts the inputs and every layer's
    params but the output layer's (``low_precision_hidden``).
    """
    if jnp.dtype(dtype) == jnp.float32:
        return apply_critics(critic, params, obs, action)
    q = apply_critics(critic, low_precision_hidden(params, dtype), obs.astype(dtype), action.astype(dtype))
    return q.astype(jnp.float32)
