"""The maths of bootstrapped critics and optimism (the paper's Section 5, Eq. 3-4, Algorithm 4).

* Every transition carries a mask of K Bernoulli(p) draws made when it enters the replay
  buffer; critic k only learns from the transitions its mask keeps (``masked_ensemble_loss``),
  so the K members see different bootstrap samples of the data and disagree where data is
  scarce.
* The critic target does not use the policy, which chases Q+ rather than any one Q_k:
  y_k = r + gamma * max_i Q'_k(s', a_i) over uniformly sampled a_i (``sampled_max_next_value``).
* The actor is regressed onto the candidate that maximises the upper bound
  Q+ = mean_k Q_k + phi * std_k Q_k (``upper_confidence_bound``).

Everything takes the ensemble as one vmapped critic (``networks.apply_critics``): no Python
loop over the K members.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from zospi_jax.core.networks import Params, candidates_q


def draw_masks(key: jax.Array, mask_prob: jax.Array, num: int, ensemble_size: int) -> jax.Array:
    """Bootstrap masks for ``num`` new transitions: [num, K] of Bernoulli(mask_prob) as floats."""
    return jax.random.bernoulli(key, mask_prob, (num, ensemble_size)).astype(jnp.float32)


def upper_confidence_bound(q: jax.Array, phi: jax.Array) -> jax.Array:
    """Eq. 4: Q+ = mean_k Q_k + phi * sqrt(1/K sum_k (Q_k - mean)^2).

    Args:
        q: ensemble values [K, ...].
        phi: optimism (traced scalar).

    Returns:
        Q+ with the leading K axis reduced away.
    """
    return jnp.mean(q, axis=0) + phi * jnp.std(q, axis=0)


def masked_ensemble_loss(q: jax.Array, target: jax.Array, mask: jax.Array) -> jax.Array:
    """Sum over critics of each critic's mean squared TD error over the transitions it keeps.

    Args:
        q: Q_k(s, a) [K, B].
        target: y [K, B] (one target per critic) or [B] (shared); its gradient is stopped.
        mask: [K, B], 1.0 where critic k keeps the transition.

    Returns:
        A scalar. A critic whose mask keeps nothing in this batch contributes 0.
    """
    chex.assert_rank([q, mask], 2)
    chex.assert_equal_shape([q, mask])
    squared = mask * (q - jax.lax.stop_gradient(target)) ** 2
    kept = jnp.maximum(jnp.sum(mask, axis=1), 1.0)
    return jnp.sum(jnp.sum(squared, axis=1) / kept)


def uniform_target_actions(key: jax.Array, ensemble_size: int, batch: int, num_samples: int,
                           action_size: int, action_low, action_high) -> jax.Array:
    """Independent uniform actions for every critic and next state: [K, B, n, A]; the box's
    ends are floats or [A] arrays."""
    return jax.random.uniform(key, (ensemble_size, batch, num_samples, action_size),
                              minval=jnp.asarray(action_low), maxval=jnp.asarray(action_high))


def sampled_max_next_value(target_params: Params, next_obs: jax.Array, actions: jax.Array) -> jax.Array:
    """max_i Q'_k(s', a_i) for every critic k and next state: the target's bootstrap term.

    Critic k scores its own samples ``actions[k]``: member k's parameters, observations and
    actions are vmapped together, so all K * B * n evaluations are one batched call.

    Args:
        target_params: target ensemble parameters of a ``Critic``, leading axis K
            (``networks.candidates_q`` evaluates them with the first layer split).
        next_obs: [B, O].
        actions: [K, B, n, A] sampled actions (``uniform_target_actions``).

    Returns:
        [K, B].
    """
    chex.assert_rank([next_obs, actions], [2, 4])
    q = jax.vmap(candidates_q, in_axes=(0, None, 0))(target_params, next_obs, actions)  # [K, B, n]
    return jnp.max(q, axis=-1)
