"""The zeroth-order step of ZOSPI (Algorithm 1, Eq. 2): sample, score, take the argmax.

For one state: candidates = [pi(s), n_local actions around pi(s), n_global actions uniform
over the action box], all clipped into the box. Scoring is done for the whole batch at once,
``[batch, candidates]`` in one critic call, and ``a+ = argmax`` is regressed on by the actor.
Because pi(s) is candidate 0, Q(s, a+) >= Q(s, pi(s)) always: when nothing beats the current
action the regression target is the action itself and the loss is zero for that state.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp


def sample_candidates(
    key: jax.Array,
    current_action: jax.Array,
    *,
    n_local: int,
    n_global: int,
    local_std: jax.Array,
    local_dist: str,
    action_low: float | jax.Array,
    action_high: float | jax.Array,
) -> jax.Array:
    """Candidate actions for ONE state (vmap for a batch).

    Args:
        key: PRNG key.
        current_action: pi(s), shape [A].
        n_local: number of local samples (static).
        n_global: number of uniform samples over the box (static).
        local_std: local scale as a fraction of the half-range (traced).
        local_dist: "gaussian" (std local_std, paper) or "uniform" (half-width local_std,
            authors' code).
        action_low, action_high: the action box: floats, or [A] arrays per dimension.

    Returns:
        [1 + n_local + n_global, A]; row 0 is ``current_action`` itself.
    """
    chex.assert_rank(current_action, 1)
    action_size = current_action.shape[0]
    if not isinstance(action_low, float):
        action_low, action_high = jnp.asarray(action_low), jnp.asarray(action_high)
    half = (action_high - action_low) / 2.0
    k_local, k_global = jax.random.split(key)
    if local_dist == "gaussian":
        noise = jax.random.normal(k_local, (n_local, action_size))
    elif local_dist == "uniform":
        noise = jax.random.uniform(k_local, (n_local, action_size), minval=-1.0, maxval=1.0)
    else:
        raise ValueError(f"unknown local_dist {local_dist!r}")
    local = current_action + local_std * half * noise
    global_ = jax.random.uniform(
        k_global, (n_global, action_size), minval=action_low, maxval=action_high
    )
    candidates = jnp.concatenate([current_action[None], local, global_], axis=0)
    return jnp.clip(candidates, action_low, action_high)


def best_candidates(candidates: jax.Array, scores: jax.Array) -> jax.Array:
    """Row-wise argmax: candidates [B, C, A], scores [B, C] -> best actions [B, A]."""
    chex.assert_rank([candidates, scores], [3, 2])
    best = jnp.argmax(scores, axis=1)
    return jnp.take_along_axis(candidates, best[:, None, None], axis=1)[:, 0]


def zeroth_order_targets(
    key: jax.Array,
    obs: jax.Array,
    current_actions: jax.Array,
    score_fn: Callable[[jax.Array, jax.Array], jax.Array],
    **sample_kwargs,
) -> tuple[jax.Array, jax.Array]:
    """a+ for every state of a batch: one batched evaluation of all candidates.

    Args:
        key: PRNG key.
        obs: [B, O] states.
        current_actions: [B, A] pi(s).
        score_fn: (obs [B, O], candidates [B, C, A]) -> scores [B, C]; called ONCE for all
            B * C candidates (``networks.score_candidates`` evaluates a critic this way without
            repeating the observations).
        **sample_kwargs: forwarded to ``sample_candidates``.

    Returns:
        (a+ [B, A] with its gradient stopped, the best scores [B]).
    """
    batch = obs.shape[0]
    keys = jax.random.split(key, batch)
    candidates = jax.vmap(lambda k, a: sample_candidates(k, a, **sample_kwargs))(
        keys, current_actions
    )
    scores = score_fn(obs, candidates)
    chex.assert_shape(scores, candidates.shape[:2])
    targets = best_candidates(candidates, scores)
    return jax.lax.stop_gradient(targets), jnp.max(scores, axis=1)
