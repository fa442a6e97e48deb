"""Silences the known messages that brax and MuJoCo print when they are imported or load a model.

Every import of this project goes through ``envs``, whose first act is ``install()``. With the
import hook of ``zospi_jax.quiet_imports`` (``Failed to import warp: ...``, which ``mujoco.mjx``
prints when NVIDIA Warp is missing, whenever it is imported), it removes exactly these messages
and nothing else:

* brax's ``UserWarning`` that "Brax System, piplines and environments are not actively being
  maintained", issued by ``brax.io.mjcf`` every time a brax task is built: a filter of that
  message from that module only.
* MuJoCo's compiler warning that the attribute ``settotalmass`` (used by brax's halfcheetah) is
  deprecated, which MuJoCo's C library prints on standard error and appends to a
  ``MUJOCO_LOG.TXT`` in the working folder: a warning handler (``mujoco.set_mju_user_warning``)
  that drops this one message and hands every other one on (to a handler set before, or to
  standard error as MuJoCo's own does, though without its log file).

Other warnings are untouched: no wholesale ``warnings.simplefilter``.
"""

from __future__ import annotations

import re
import sys
import warnings

BRAX_DEPRECATION = r"Brax System, piplines and environments are not actively being maintained"
"""Start of brax's ``UserWarning`` (its own spelling), issued by ``brax.io.mjcf``."""
MUJOCO_DEPRECATIONS = re.compile(r"compiler attribute 'settotalmass' is deprecated")
"""MuJoCo compiler warnings dropped by the handler (the start of their text)."""

_installed = False


def install() -> None:
    """Installs the two filters (importing MuJoCo, not brax or ``mujoco.mjx``); idempotent."""
    global _installed
    if _installed:
        return
    _installed = True
    warnings.filterwarnings("ignore", message=BRAX_DEPRECATION, category=UserWarning, module=r"brax\.io\.mjcf")
    _install_mujoco_warning_handler()


def _install_mujoco_warning_handler() -> None:
    try:
        import mujoco
    except ImportError:
        return
    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if MUJOCO_DEPRECATIONS.match(message):
            return
        if previous is not None:
            previous(message)
        else:
            print(f"WARNING: {message}\n", file=sys.stderr)  # MuJoCo's default text

    mujoco.set_mju_user_warning(handler)
