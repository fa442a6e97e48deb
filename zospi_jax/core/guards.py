"""Numerical guards: a cheap non-finite flag computed inside the jitted step.

Every training iteration checks the quantities below with one ``isfinite`` reduction each
and folds the result into two ``TrainState`` leaves: ``nonfinite`` (a bitmask of the
quantities that went non-finite first; 0 while everything is finite) and ``nonfinite_step``
(the env step at which that happened; -1 while finite). Only the first bad iteration is
kept, because everything downstream of a NaN is NaN too and says nothing new. The Python loop
(``runner.train``) reads the two scalars after each chunk and stops the run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

QUANTITIES = ("reward", "critic_loss", "actor_loss", "q_mean", "actor_params", "critic_params")
"""Bit i of ``TrainState.nonfinite`` is set when ``QUANTITIES[i]`` was non-finite."""


class NonFiniteError(RuntimeError):
    """Training produced a non-finite value; the message names the quantity and the step."""


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def nonfinite_mask(reward, losses, actor_params, critic_params) -> jax.Array:
    """Bitmask (int32) of the ``QUANTITIES`` that are not finite.

    Args:
        reward: this iteration's rewards [num_envs].
        losses: mean (critic_loss, actor_loss, q_mean) over this iteration's updates [3].
        actor_params: actor parameters after the updates.
        critic_params: critic ensemble parameters after the updates.
    """
    finite = jnp.stack([
        jnp.all(jnp.isfinite(reward)), jnp.isfinite(losses[0]), jnp.isfinite(losses[1]),
        jnp.isfinite(losses[2]), _all_finite(actor_params), _all_finite(critic_params),
    ])
    return jnp.sum(jnp.where(finite, 0, 2 ** jnp.arange(len(QUANTITIES))).astype(jnp.int32))


def fold(nonfinite, nonfinite_step, mask, env_steps):
    """Keeps the first non-zero ``mask`` and the env step it came at."""
    first = (nonfinite == 0) & (mask != 0)
    return jnp.where(first, mask, nonfinite), jnp.where(first, env_steps, nonfinite_step)


def names(mask: int) -> list[str]:
    """The quantity names whose bits are set in ``mask``."""
    return [name for i, name in enumerate(QUANTITIES) if int(mask) >> i & 1]


def message(mask: int, step: int) -> str:
    """What the run says when it stops: which quantities, at which env step."""
    return f"non-finite {', '.join(names(mask))} at env step {int(step)}"
