"""The one function brax 0.14.2's trainers need from jax that jax 0.10 removed.

``brax.training.agents.sac`` / ``ppo`` (and ``brax.training.pmap``) call
``jax.device_put_replicated(tree, devices)``, which jax removed in 0.10 (the CPU here runs
0.10.2, jax 0.11.2 on the GPU). ``install()`` provides it again, with the old semantics:
every leaf gets a new leading axis of size ``len(devices)``, slice i lives on ``devices[i]``,
which is the layout brax's ``pmap``-ed training steps expect.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_put_replicated(tree: Any, devices: Sequence[jax.Device]) -> Any:
    """Stacks ``tree`` ``len(devices)`` times on a new leading axis, sharded over ``devices``.

    Args:
        tree: a pytree of arrays (or scalars).
        devices: the devices to replicate onto (brax passes ``jax.local_devices()[:n]``).

    Returns:
        The same pytree, every leaf of shape ``[len(devices), *leaf.shape]``.
    """
    devices = list(devices)
    sharding = NamedSharding(Mesh(np.array(devices), ("replica",)), PartitionSpec("replica"))

    def replicate(leaf):
        leaf = jnp.asarray(leaf)
        return jax.device_put(jnp.broadcast_to(leaf, (len(devices), *leaf.shape)), sharding)

    return jax.tree.map(replicate, tree)


def install() -> None:
    """Makes ``jax.device_put_replicated`` available when this jax lacks it (idempotent)."""
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = device_put_replicated
