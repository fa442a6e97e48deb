"""What the members of one compiled program share: the static fields, their check, and the
stacked keys and hyper-parameters that a population's vmap takes. Used by the run driver and by
populations alike (``zospi_jax.run.population`` re-exports them)."""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp

from zospi_jax.config import Config, ConfigError, HyperParams

TRACED_FIELDS: tuple[str, ...] = HyperParams.field_names()
"""The traced Config fields every algorithm shares; ``traced_names`` adds the algorithm's own."""
STATIC_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(Config) if f.name not in TRACED_FIELDS and f.name != "seed"
)
"""Config fields that are part of the compiled program: members differing in one of them
are trained in separate calls (``algo_kwargs`` without the algorithm's traced settings)."""


def traced_names(config: Config) -> tuple[str, ...]:
    """What may differ between the members of one compiled call of ``config``'s algorithm,
    besides the seed: the shared traced fields and the algorithm's traced settings."""
    return TRACED_FIELDS + config.algorithm.traced


def static_key(config: Config) -> tuple:
    """The static fields of ``config`` and its algorithm's static settings, as (name, value)
    pairs: members with equal keys share one compiled call."""
    traced = set(config.algorithm.traced)
    settings = config.algo_settings
    own = [(f.name, getattr(settings, f.name)) for f in dataclasses.fields(settings) if f.name not in traced] \
        if settings is not None else []
    return tuple((name, getattr(config, name)) for name in STATIC_FIELDS if name != "algo_kwargs") + tuple(own)


def check_static(configs: Sequence[Config]) -> None:
    """Raises ``ConfigError`` unless ``configs`` is non-empty and shares every static field."""
    if not configs:
        raise ConfigError("a group needs at least one member")
    keys = [dict(static_key(c)) for c in configs]
    names = {n for k in keys for n in k}
    differing = sorted({n for n in names if len({repr(k.get(n, "<none>")) for k in keys}) > 1})
    if differing:
        raise ConfigError(f"members of one call must share static fields; they differ in {', '.join(differing)}")


def stack_inputs(configs: Sequence[Config]) -> tuple[jax.Array, HyperParams]:
    """Keys ``[P, 2]`` (``PRNGKey(seed)``, as the plain runner uses) and ``HyperParams`` with
    leaves ``[P]``."""
    keys = jnp.stack([jax.random.PRNGKey(c.seed) for c in configs])
    hp = jax.tree.map(lambda *xs: jnp.stack(xs), *[c.hyperparams() for c in configs])
    return keys, hp
