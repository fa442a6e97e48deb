"""The zeroth-order step of ZOSPI (Algorithm 1, Eq. 2): sample, score, take the argmax.

For one state: candidates = [a0, n_local actions around a0, n_global actions uniform over the
global box], where a0 is the centre action (pi(s), or the target actor's action) and the box is
the action box (``global_range`` 1) or a wider one. Scoring is done for the whole batch at once,
``[batch, candidates]`` in one critic call, and ``a+ = argmax`` is regressed on by the actor.
Because a0 is candidate 0, Q(s, a+) >= Q(s, a0) always: when nothing beats the centre action
the regression target is the centre itself.

``search="refine"`` is the paper's Algorithm 3 (appendix B, consistent iteration): each global
sample is first moved by a few steps of local search (``refine_points``), so that a+ is the
best of a0, the local samples and the refined points. The candidate count stays
``1 + n_local + n_global``.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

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
    global_range: float = 1.0,
    clip_global: bool = True,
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
        global_range: half-width of the global box around the box's centre, as a multiple of
            the action half-range (static; 1: the action box itself).
        clip_global: clip the global samples into the action box (the current action and the
            local samples are always clipped).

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
    local = jnp.clip(current_action + local_std * half * noise, action_low, action_high)
    global_ = global_samples(k_global, n_global, action_size, action_low, action_high, global_range)
    if clip_global:
        global_ = jnp.clip(global_, action_low, action_high)
    return jnp.concatenate([jnp.clip(current_action, action_low, action_high)[None], local, global_], axis=0)


def global_samples(key: jax.Array, n: int, action_size: int, action_low: float, action_high: float,
                   global_range: float = 1.0) -> jax.Array:
    """[n, A] uniform samples over the box of half-width ``global_range`` x the half-range
    around the action box's centre (unclipped)."""
    if global_range == 1.0:  # the action box's own bounds, bit for bit
        low, high = action_low, action_high
    else:
        centre, half = (action_low + action_high) / 2.0, (action_high - action_low) / 2.0
        low, high = centre - global_range * half, centre + global_range * half
    return jax.random.uniform(key, (n, action_size), minval=low, maxval=high)


def refine_points(
    key: jax.Array,
    obs: jax.Array,
    points: jax.Array,
    score_fn: Callable[[jax.Array, jax.Array], jax.Array],
    *,
    steps: int,
    n_samples: int,
    scale: float,
    step_size: float,
    action_low: float,
    action_high: float,
    clip: bool = True,
) -> jax.Array:
    """Algorithm 3's inner loop for every point of every state, batched.

    Each step draws ``n_samples`` Gaussian points ``p + scale * half * e`` around every point p
    (e ~ N(0, I)), scores all of them for all states in ONE ``score_fn`` call, and moves
    p <- p + step_size * (argmax_j Q(s, p_j) - p).

    Args:
        key: PRNG key.
        obs: [B, O] states.
        points: [B, G, A] starting points (the global samples).
        score_fn: (obs [B, O], candidates [B, C, A]) -> scores [B, C].
        steps: m, the number of local-search steps (static).
        n_samples: samples per point and step (static).
        scale: mu, the sample scale as a fraction of the action half-range.
        step_size: h, the fraction of the way to the best sample taken per step.
        action_low, action_high: the action box.
        clip: keep the samples and points inside the action box.

    Returns:
        [B, G, A] refined points.
    """
    chex.assert_rank([obs, points], [2, 3])
    batch, num_points, action_size = points.shape
    half = (action_high - action_low) / 2.0

    def one_step(p, k):
        noise = jax.random.normal(k, (batch, num_points, n_samples, action_size))
        samples = p[:, :, None, :] + scale * half * noise
        if clip:
            samples = jnp.clip(samples, action_low, action_high)
        scores = score_fn(obs, samples.reshape(batch, num_points * n_samples, action_size))
        best = jnp.argmax(scores.reshape(batch, num_points, n_samples), axis=-1)
        best_samples = jnp.take_along_axis(samples, best[..., None, None], axis=2)[:, :, 0]
        p = p + step_size * (best_samples - p)
        return (jnp.clip(p, action_low, action_high) if clip else p), None

    points, _ = jax.lax.scan(one_step, points, jax.random.split(key, steps))
    return points


def best_candidates(candidates: jax.Array, scores: jax.Array) -> jax.Array:
    """Row-wise argmax: candidates [B, C, A], scores [B, C] -> best actions [B, A]."""
    chex.assert_rank([candidates, scores], [3, 2])
    best = jnp.argmax(scores, axis=1)
    return jnp.take_along_axis(candidates, best[:, None, None], axis=1)[:, 0]


class SearchResult(NamedTuple):
    """The outcome of the zeroth-order search for a batch of states."""

    action: jax.Array
    """a+ [B, A], gradient stopped."""
    score: jax.Array
    """The score of a+ [B]."""
    centre_score: jax.Array
    """The score of candidate 0, the centre action [B]."""
    index: jax.Array | None = None
    """Which candidate won [B]: 0 the centre, then the local samples, then the global samples (or,
    with ``refine``, the refined points), in ``sample_candidates``' order."""


def zeroth_order_search(
    key: jax.Array,
    obs: jax.Array,
    current_actions: jax.Array,
    score_fn: Callable[[jax.Array, jax.Array], jax.Array],
    *,
    search: str = "sample",
    refine: dict | None = None,
    transform: Callable[[jax.Array, jax.Array], jax.Array] | None = None,
    **sample_kwargs,
) -> SearchResult:
    """a+ for every state of a batch.

    Args:
        key: PRNG key.
        obs: [B, O] states.
        current_actions: [B, A] the centre actions (candidate 0).
        score_fn: (obs [B, O], candidates [B, C, A]) -> scores [B, C]; with ``search="sample"``
            called ONCE for all B * C candidates (``networks.score_candidates`` evaluates a
            critic this way without repeating the observations); ``"refine"`` adds one call per
            refinement step.
        search: "sample" (Algorithm 1: argmax over the sampled candidates) or "refine"
            (Algorithm 3: the global samples are first moved by ``refine_points``).
        refine: with ``search="refine"``, the keyword arguments ``steps``, ``n_samples``,
            ``scale`` and ``step_size`` of ``refine_points``.
        transform: (obs [B, O], candidates [B, C - 1, A]) -> candidates: applied to every
            candidate but the centre before scoring (the authors' perturbation network); a+ is
            the transformed candidate that scores best. None: the candidates as sampled.
        **sample_kwargs: forwarded to ``sample_candidates``.

    Returns:
        ``SearchResult`` (a+, its score, the centre's score).
    """
    batch = obs.shape[0]
    k_sample, k_refine = jax.random.split(key) if search == "refine" else (key, None)
    keys = jax.random.split(k_sample, batch)
    candidates = jax.vmap(lambda k, a: sample_candidates(k, a, **sample_kwargs))(
        keys, current_actions
    )
    if search == "refine":
        n_global = sample_kwargs["n_global"]
        first_global = candidates.shape[1] - n_global
        refined = refine_points(k_refine, obs, candidates[:, first_global:], score_fn,
                                action_low=sample_kwargs["action_low"], action_high=sample_kwargs["action_high"],
                                clip=sample_kwargs.get("clip_global", True), **(refine or {}))
        candidates = jnp.concatenate([candidates[:, :first_global], refined], axis=1)
    elif search != "sample":
        raise ValueError(f"unknown zo_search {search!r}")
    if transform is not None:
        candidates = jnp.concatenate([candidates[:, :1], transform(obs, candidates[:, 1:])], axis=1)
    scores = score_fn(obs, candidates)
    chex.assert_shape(scores, candidates.shape[:2])
    targets = best_candidates(candidates, scores)
    return SearchResult(jax.lax.stop_gradient(targets), jnp.max(scores, axis=1), scores[:, 0],
                        jnp.argmax(scores, axis=1))
