"""The algorithm registry: every algorithm, built-in or a user's, is an ``Algorithm`` found by
its name.

An algorithm is one module that builds an ``Algorithm`` and calls ``register_algorithm`` on
import. The trainer, the config's checks, the memory estimate, saved policies and the CLI only
ever ask the registry. A user's algorithm (one that regresses onto the mean of its top-k
candidates, say) is registered the same way from outside the package, and then
``train(Config(algo="mine", ...))``, populations and sweeps run it::

    from zospi_jax.algos import Algorithm, register_algorithm
    register_algorithm(Algorithm(name="mine", summary="...", schedule=..., make_actor_loss=...,
                                 make_next_value=...))

``docs/design.md`` walks through a whole example.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

from zospi_jax.algos.base import (ActorLoss, Networks, NextValue, RunConfig, Schedule, Traced, default_critic,
                                  default_optimizers, deterministic_actor, make_critic_loss, make_noisy_behaviour)


class AlgorithmError(ValueError):
    """An unknown algorithm name, a clashing registration, or a bad algorithm setting."""


class ExtraState(NamedTuple):
    """An algorithm's own state beside the actor, critics and their targets (a temperature and
    its optimiser, a further network, ...), kept in ``TrainState.extra``."""

    init: Callable[[Any], Any]
    """``(key) -> state``: a pytree of arrays."""
    update: Callable[[Any, dict, Traced], Any]
    """``(state, actor_aux, hp) -> state``: run after each actor step, with the ``aux`` dict
    that step's ``actor_loss`` returned."""


def _one_action(config: RunConfig) -> int:
    return 1


@dataclass(frozen=True)
class Algorithm:
    """Everything that makes an algorithm itself; the trainer supplies the rest (envs, replay,
    the critic loss, optimisers, targets, evaluation)."""

    name: str
    summary: str
    """One line for ``zospi algos`` and ``--help``."""
    schedule: Callable[[RunConfig], Schedule]
    """``(config) -> Schedule``: the number of critics, how often the actor and the targets step,
    and whether transitions carry bootstrap masks."""
    make_actor_loss: Callable[[Networks, RunConfig], ActorLoss]
    """``(nets, config) -> actor_loss(actor_params, view, obs, key, hp) -> (loss, aux)``."""
    make_next_value: Callable[[Networks, RunConfig], NextValue]
    """``(nets, config) -> next_value(view, next_obs, key, hp)``: the critic target's next value."""
    make_actor: Callable[[RunConfig, int, Any, Any], Any] = deterministic_actor
    """``(config, action_size, action_low, action_high) -> flax module`` whose ``apply(params,
    obs)`` is the greedy action (evaluation, saved policies). Its parameters may have any
    structure: nothing outside the algorithm reads their names."""
    policy_params: Callable[[Any], Any] = lambda actor_params: actor_params
    """``(actor_params) -> params``: what of the actor's parameters a saved policy keeps (all of
    them by default); the saved policy acts by ``make_actor(...).apply(kept, obs)``. It selects
    from the tree, so it works alike on a population's stacked parameters."""
    make_critic: Callable[[RunConfig], Any] = default_critic
    """``(config) -> flax module`` of ONE critic, ``apply(params, obs [B, O], action [B, A]) -> Q [B]``;
    the trainer initialises ``Schedule.num_critics`` of them as one stacked ensemble (``nets.critic``,
    applied with ``networks.apply_critics``). The zeroth-order algorithms' fast candidate scoring
    reads the default critic's layers; an algorithm with a critic of its own scores through its
    ``apply``."""
    make_critic_loss: Callable[[Networks, NextValue], Callable] = make_critic_loss
    """``(nets, next_value) -> critic_loss(critic_params, view, batch, key, hp) -> (loss, q_mean)``:
    the loss of the stacked critics (default: each critic's squared TD error to r + gamma * (1 -
    terminated) * next value, summed over critics; ``next_value`` is ``make_next_value``'s)."""
    make_optimizers: Callable[[RunConfig], tuple] = default_optimizers
    """``(config) -> (actor transform, critic transform)``, optax, before the learning rate
    (default: Adam's moments for both)."""
    make_behaviour: Callable[[Networks, RunConfig], Callable] = make_noisy_behaviour
    """``(nets, config) -> behaviour_action(key, actor_params, obs, hp, random_phase)``: the
    action taken while collecting (``random_phase``: the warm-up, uniform actions)."""
    make_extra: Callable[[Networks, RunConfig], ExtraState] | None = None
    """The algorithm's own state, if it keeps any (``ExtraState``)."""
    settings: type | None = None
    """A frozen dataclass of the algorithm's own settings, each field documented and checked in
    its ``__post_init__`` (raise ``ValueError`` naming the setting); fields are bool, int, float,
    str or a ``Literal`` of those. A run sets them as ``Config.algo_kwargs``
    (``Config(algo_kwargs={"n_global": 10})``, ``--algo-kwargs name=value``), or by name on the
    command line and in files (``--n-global 10``, a YAML key); ``config.algo_settings`` is the
    checked object. They are static (changing one recompiles) except those named in ``traced``."""
    older_settings: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict, hash=False)
    """Names of older versions that stand for some of these settings: ``{old name: (settings it
    sets)}``. TD3's ``{"policy_delay": ("actor_every", "target_every")}`` reads the shared field
    ``policy_delay`` of older configs and run folders. Another algorithm drops such a name (it
    changed nothing there)."""
    traced: tuple[str, ...] = ()
    """Float settings that are traced, like the learning rates: the losses read them from
    ``hp.algo[name]``, and members of a population that differ only in them share one compiled
    call (a sweep over ``local_std``, say)."""
    validate: Callable[[RunConfig], None] | None = None
    """``(config) -> None``: raises ``ValueError`` naming the field for a config this algorithm
    cannot run; called by ``Config``'s checks before anything compiles."""
    diagnostics: tuple[str, ...] = ()
    """Entries of the ``aux`` dict of ``actor_loss`` reported as metrics (scalars), averaged over
    each chunk's actor steps: the columns after q_mean in metrics.csv."""
    scored_actions: Callable[[RunConfig], int] = _one_action
    """Actions each critic scores per state in one actor update (a zeroth-order search's
    candidates; 1 for a policy gradient): the memory estimate's row count."""

    def __post_init__(self):
        hints = typing.get_type_hints(self.settings) if self.settings is not None else {}
        for name in self.traced:
            if hints.get(name) is not float:
                raise AlgorithmError(f"algo {self.name}: traced setting {name!r} must be a float field of its settings")

    @property
    def setting_names(self) -> tuple[str, ...]:
        """The names of the algorithm's own settings (none without ``settings``)."""
        return tuple(f.name for f in dataclasses.fields(self.settings)) if self.settings is not None else ()

    def read_settings(self, values: dict[str, Any]) -> Any:
        """``values`` (from ``Config.algo_kwargs``) as this algorithm's settings object, checked
        key by key and type by type (ints are accepted for floats)."""
        if self.settings is None:
            if values:
                raise AlgorithmError(f"algo {self.name} takes no algo_kwargs; got {', '.join(sorted(values))}")
            return None
        fields = {f.name: f for f in dataclasses.fields(self.settings)}
        unknown = sorted(set(values) - set(fields))
        if unknown:
            raise AlgorithmError(f"algo {self.name} has no setting {unknown[0]!r}; its settings: {', '.join(fields)}")
        hints = typing.get_type_hints(self.settings)
        checked = {name: _check_setting(self.name, name, value, hints[name]) for name, value in values.items()}
        try:
            return self.settings(**checked)
        except ValueError as err:
            raise AlgorithmError(f"algo {self.name}: {err}") from None


def _check_setting(algo: str, name: str, value: Any, hint: Any) -> Any:
    if typing.get_origin(hint) is typing.Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise AlgorithmError(f"algo {algo}: setting {name} must be one of {', '.join(map(str, allowed))}; "
                                 f"got {value!r}")
        return value
    if hint is str and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = str(value)  # text that reads as a number (``--algo-kwargs widths=64``)
    wanted = {bool: "true or false", int: "an integer", float: "a number", str: "text"}.get(hint)
    ok = (isinstance(value, bool) if hint is bool else
          isinstance(value, int) and not isinstance(value, bool) if hint is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) if hint is float else
          isinstance(value, str) if hint is str else True)
    if not ok:
        raise AlgorithmError(f"algo {algo}: setting {name} must be {wanted}, got {value!r}")
    return float(value) if hint is float else value


_REGISTRY: dict[str, Algorithm] = {}


def register_algorithm(algorithm: Algorithm, *, replace: bool = False) -> Algorithm:
    """Makes ``algorithm`` available by its name to ``Config(algo=...)``, the CLI, populations
    and sweeps. A name already taken is refused unless ``replace``. Returns ``algorithm``."""
    if not algorithm.name.isidentifier():
        raise AlgorithmError(f"an algorithm's name must be a Python identifier, got {algorithm.name!r}")
    if algorithm.name in _REGISTRY and not replace:
        raise AlgorithmError(f"algo {algorithm.name!r} is registered already; pass replace=True to replace it")
    _REGISTRY[algorithm.name] = algorithm
    from zospi_jax import plugins

    plugins.note_registration("algo", algorithm.name)  # a run folder records the plug-in it came from
    return algorithm


def get_algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``; an unknown name raises ``AlgorithmError`` naming the
    closest registered ones."""
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=3)
        hint = (f" (did you mean {', '.join(close)}? " if close else " (") + \
            "an algorithm of your own: import its module first, or give zospi --plugin MODULE_OR_FILE)"
        raise AlgorithmError(f"algo must be one of {', '.join(_REGISTRY)}; got {name!r}{hint}")
    return _REGISTRY[name]


def all_setting_names() -> frozenset[str]:
    """Every setting some registered algorithm declares."""
    return frozenset(n for algorithm in _REGISTRY.values() for n in algorithm.setting_names)


def algorithms_declaring(name: str) -> tuple[str, ...]:
    """The registered algorithms that declare the setting ``name``."""
    return tuple(a.name for a in _REGISTRY.values() if name in a.setting_names)


def all_older_setting_names() -> frozenset[str]:
    """Every older name some registered algorithm reads (``Algorithm.older_settings``)."""
    return frozenset(n for algorithm in _REGISTRY.values() for n in algorithm.older_settings)


def algorithm_names() -> tuple[str, ...]:
    """The registered algorithms, in registration order (the built-ins first)."""
    return tuple(_REGISTRY)
