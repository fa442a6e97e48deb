"""Algorithms as plug-ins: one module each, found by name through the registry.

``register_algorithm`` adds one (see ``registry``). The built-ins are the other modules of this
folder: each registers itself when imported, and importing this package imports them all, so
that a new built-in is one new file.
"""

import importlib
import pkgutil

from zospi_jax.algos.base import (SMOOTHING_TRACED, LearnerView, Networks, Schedule, TargetSmoothing, Transition,
                                  default_critic, default_optimizers, deterministic_actor, make_critic_loss,
                                  make_noisy_behaviour, make_policy_next_value)
from zospi_jax.algos.registry import (Algorithm, AlgorithmError, ExtraState, algorithm_names, algorithms_declaring,
                                      all_older_setting_names, all_setting_names, get_algorithm, register_algorithm)

_MACHINERY = {"base", "registry"}
BUILT_INS = tuple(m.name for m in sorted(pkgutil.iter_modules(__path__), key=lambda m: (not m.name.startswith("zospi"), m.name))
                  if m.name not in _MACHINERY)
"""The modules of the built-in algorithms (each registers one or more), the zeroth-order ones first."""
for _module in BUILT_INS:
    importlib.import_module(f"{__name__}.{_module}")
DEFAULT_ALGORITHM = "zospi"
"""The algorithm a ``Config`` runs unless it names another."""

__all__ = ["Algorithm", "AlgorithmError", "BUILT_INS", "DEFAULT_ALGORITHM", "ExtraState", "LearnerView", "Networks", "Schedule",
           "SMOOTHING_TRACED", "TargetSmoothing", "Transition", "algorithm_names", "algorithms_declaring", "all_older_setting_names", "all_setting_names", "default_critic", "default_optimizers", "deterministic_actor", "get_algorithm", "make_critic_loss",
           "make_noisy_behaviour", "make_policy_next_value", "register_algorithm"]
