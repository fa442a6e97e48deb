"""Running observation normalisation (optional, ``Config.normalize_obs``; off as in the paper).

The statistics are a pytree inside ``TrainState`` (so checkpoints save them and populations
vmap them). The replay keeps raw observations; batches are normalised with the current
statistics when they are sampled, as brax's trainers do.

Why not brax's ``training.acme.running_statistics``: it computes the same statistics (fed one
stream of 4000 three-dimensional observations in batches of 10, its mean and std agree with
these to 5e-7), but its state holds a Python float leaf (``std_eps``) beside the arrays and
splits its count into two uint32 leaves. A population vmaps and slices the training state leaf
by leaf (``training.population_axes``, ``driver.Program``), and ``jax.vmap`` rejects that float
leaf ("vmap was requested to map its argument along axis 0 ... rank ... only 0"). These 30
lines keep every leaf an array of the member's shape.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class RunningStats:
    count: jax.Array
    mean: jax.Array
    m2: jax.Array
    """Sum of squared deviations from the mean (Welford)."""


def init_stats(size: int) -> RunningStats:
    return RunningStats(count=jnp.zeros(()), mean=jnp.zeros((size,)), m2=jnp.zeros((size,)))


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """Adds a batch [N, size] of observations (Chan et al.'s parallel combination)."""
    n = jnp.asarray(batch.shape[0], jnp.float32)
    batch_mean = jnp.mean(batch, axis=0)
    batch_m2 = jnp.sum((batch - batch_mean) ** 2, axis=0)
    count = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * n / count
    m2 = stats.m2 + batch_m2 + delta**2 * stats.count * n / count
    return RunningStats(count=count, mean=mean, m2=m2)


def normalize(stats: RunningStats, obs: jax.Array, clip: float = 10.0) -> jax.Array:
    """(obs - mean) / std, clipped to [-clip, clip]; the identity before any data is seen."""
    var = jnp.where(stats.count > 1, stats.m2 / jnp.maximum(stats.count, 1.0), 1.0)
    return jnp.clip((obs - stats.mean) / jnp.sqrt(var + 1e-8), -clip, clip)
