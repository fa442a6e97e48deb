"""Silences the known messages that brax and MuJoCo print when they are imported or load a model.

Every import of this project goes through ``envs`` (``zospi_jax`` imports it before anything
that imports brax or MuJoCo), whose first act is ``install()``. It removes exactly these
messages and nothing else:

* ``Failed to import warp: ...`` and ``Failed to import mujoco_warp: ...``: ``mujoco.mjx``
  prints them on standard output (with ``print``) when it is imported without NVIDIA Warp,
  which this project never uses (its MJX runs on JAX). They would end up in the output of
  ``zospi envs`` or ``zospi eval``; ``mujoco.mjx`` is therefore imported here, with standard
  output captured for that one import, and every other line it printed is written back.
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

import contextlib
import io
import re
import sys
import warnings

from zospi_jax.quiet_imports import WARP_PRINTS  # noqa: E402  (the one pattern of those lines)
BRAX_DEPRECATION = r"Brax System, piplines and environments are not actively being maintained"
"""Start of brax's ``UserWarning`` (its own spelling), issued by ``brax.io.mjcf``."""
MUJOCO_DEPRECATIONS = re.compile(r"compiler attribute 'settotalmass' is deprecated")
"""MuJoCo compiler warnings dropped by the handler (the start of their text)."""

_installed = False


def install() -> None:
    """Imports ``mujoco.mjx`` without its Warp messages and installs the two filters; idempotent."""
    global _installed
    if _installed:
        return
    _installed = True
    warnings.filterwarnings("ignore", message=BRAX_DEPRECATION, category=UserWarning, module=r"brax\.io\.mjcf")
    _import_mjx_quietly()
    _install_mujoco_warning_handler()


def _import_mjx_quietly() -> None:
    if "mujoco.mjx" in sys.modules:  # imported before this project: its lines are out already
        return
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            import mujoco.mjx  # noqa: F401
    except ImportError:  # no MJX in this MuJoCo: brax's own import will say so
        pass
    finally:
        kept = "".join(line for line in captured.getvalue().splitlines(keepends=True) if not WARP_PRINTS.match(line))
        if kept and sys.stdout is not None:
            sys.stdout.write(kept)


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
