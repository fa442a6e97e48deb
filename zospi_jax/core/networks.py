"""Actor and critic networks; a critic ensemble is ONE critic vmapped over stacked params.

Twin critics (K=2), a single critic (K=1) and a bootstrapped ensemble (K>2) are the same
code: parameters carry a leading axis of size K and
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


def as_box(bound: float | Sequence[float]) -> float | jax.Array:
    """An end of the action box for arithmetic: a float stays a float (one bound for every
    dimension), a per-dimension sequence becomes a float32 array [A] that broadcasts over [..., A]."""
    return bound if isinstance(bound, float) else jnp.asarray(bound, jnp.float32)


class Actor(nn.Module):
    """Deterministic policy: MLP -> tanh -> scaled into the action box [low, high] (floats, or
    per-dimension tuples: module fields stay hashable)."""

    hidden: Sequence[int]
    action_size: int
    action_low: float | tuple[float, ...] = -1.0
    action_high: float | tuple[float, ...] = 1.0

    @nn.compact
    def __call__(self, obs):
        raw = jnp.tanh(MLP(self.hidden, self.action_size)(obs))
        low, high = as_box(self.action_low), as_box(self.action_high)
        return low + (high - low) / 2.0 * (raw + 1.0)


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


def _layer_names(layers: dict) -> list[str]:
    """An MLP's Dense layer names in the order they apply (Dense_0 .. Dense_n, numerically)."""
    return sorted(layers, key=lambda name: int(name.rsplit("_", 1)[1]))


def _dense_layers(params: Params) -> list[dict]:
    """One critic member's Dense layers in order (Critic = MLP_0 of Dense_0 .. Dense_n)."""
    if set(params["params"]) != {"MLP_0"}:
        raise ValueError(f"not a Critic's params: top-level modules {sorted(params['params'])}")
    layers = params["params"]["MLP_0"]
    return [layers[name] for name in _layer_names(layers)]


def candidates_q(params: Params, obs: jax.Array, candidates: jax.Array) -> jax.Array:
    """ONE critic member on C candidate actions per state: obs [B, O], candidates [B, C, A] -> Q [B, C].

    The same function as ``Critic.apply`` on (each state repeated C times, its candidates), up to
    float rounding, at less cost: the first layer's kernel is split into its observation rows and
    its action rows, so ``obs @ W_obs + b`` is computed once per state (B rows) and only
    ``candidates @ W_act`` once per candidate (B * C rows), and the repeated observations are never
    materialised. For humanoid (244 observation and 17 action dims, 256x256) this halves the
    scoring FLOPs; for hopper (11 + 3) it saves little. Computes in the params' and inputs' promoted
    dtype, as ``nn.Dense`` does (see ``low_precision_hidden``).
    """
    first, *rest = _dense_layers(params)
    num_obs = obs.shape[-1]
    h = (obs @ first["kernel"][:num_obs] + first["bias"])[:, None, :] + candidates @ first["kernel"][num_obs:]
    for layer in rest:
        h = nn.relu(h) @ layer["kernel"] + layer["bias"]
    return h[..., 0]


def score_candidates(dtype, params: Params, obs: jax.Array, candidates: jax.Array) -> jax.Array:
    """All K members on every candidate of every state: obs [B, O], candidates [B, C, A] -> Q [K, B, C].

    ``candidates_q`` vmapped over the stacked members; float32 Q whatever ``dtype`` the hidden
    layers compute in (a lower one casts the inputs and every layer but the output layer, as
    ``low_precision_hidden`` says).
    """
    if jnp.dtype(dtype) != jnp.float32:
        params, obs, candidates = low_precision_hidden(params, dtype), obs.astype(dtype), candidates.astype(dtype)
    q = jax.vmap(candidates_q, in_axes=(0, None, None))(params, obs, candidates)
    return q.astype(jnp.float32)


def low_precision_hidden(params: Params, dtype) -> Params:
    """Critic (or ensemble) params with every Dense layer but the LAST cast to ``dtype``.

    Flax's ``Dense`` computes in the promoted type of its input and kernel, so with these
    params and ``dtype`` inputs the hidden layers run in ``dtype`` and the output layer, whose
    params stay float32, in float32: the Q values keep float32's resolution for ranking.
    """
    layers = params["params"]["MLP_0"]
    last = _layer_names(layers)[-1]
    cast = {name: (layer if name == last else jax.tree.map(lambda p: p.astype(dtype), layer))
            for name, layer in layers.items()}
    return {**params, "params": {**params["params"], "MLP_0": cast}}
