"""Holds back the two lines ``mujoco.mjx`` prints on standard output when NVIDIA Warp is missing
(``Failed to import warp: ...``, ``Failed to import mujoco_warp: ...``), whoever imports it and
whenever: ``import zospi_jax`` installs an import hook for ``mujoco.mjx.warp`` that runs that one
module with its standard output captured, drops exactly those lines and writes every other one
back. It costs nothing until MuJoCo is imported, so ``zospi --help`` starts without jax or brax;
an import of brax before ``zospi_jax`` has printed them already (import ``zospi_jax`` first).

``skip_absent_tpu`` holds back libtpu's start-up warnings on a machine with libtpu but no TPU."""

from __future__ import annotations

import contextlib
import glob
import importlib.abc
import importlib.util
import io
import os
import re
import sys

WARP_PRINTS = re.compile(r"Failed to import (warp|mujoco_warp): .*No module named .*warp")
"""A line ``mujoco.mjx`` prints when NVIDIA Warp is not installed (this project never uses it)."""
MODULE = "mujoco.mjx.warp"
"""The module that prints them."""


def filtered(text: str) -> str:
    """``text`` without the Warp lines."""
    return "".join(line for line in text.splitlines(keepends=True) if not WARP_PRINTS.match(line))


class _QuietWarp(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != MODULE:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
                run = spec.loader.exec_module

                def exec_module(module, run=run):
                    captured = io.StringIO()
                    try:
                        with contextlib.redirect_stdout(captured):
                            run(module)
                    finally:
                        kept = filtered(captured.getvalue())
                        if kept and sys.stdout is not None:
                            sys.stdout.write(kept)

                spec.loader.exec_module = exec_module
                return spec
        return None


def install() -> None:
    """Puts the hook first on ``sys.meta_path``; idempotent."""
    if not any(isinstance(f, _QuietWarp) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietWarp())


TPU_DEVICE_NODES = ("/dev/accel*", "/dev/vfio/[0-9]*")
"""Where a TPU VM's chips appear (the nodes jax's own hardware check looks for)."""
GPU_DEVICE_NODES = ("/dev/nvidia[0-9]*", "/dev/kfd")
"""Where an NVIDIA or AMD GPU appears."""


def _present(patterns: tuple[str, ...]) -> bool:
    return any(glob.glob(pattern) for pattern in patterns)


def skip_absent_tpu() -> bool:
    """With libtpu installed (``pip install -e '.[tpu]'``, for ``zospi bench --tpu``) on a machine
    that has no TPU, jax's first backend start loads libtpu, which prints a screen of
    ``could not determine TPU accelerator type`` warnings to standard error (jax-ml/jax#11668).
    On such a machine with no GPU either, this sets ``JAX_PLATFORMS=cpu`` before jax is imported:
    the CPU is then the only backend jax starts, as it would be anyway, and libtpu still compiles
    for TPU topologies (``zospi_jax.run.tpu``). Nothing changes where ``JAX_PLATFORMS`` is set,
    jax is already imported, libtpu is absent, or a TPU or GPU device node exists. Returns
    whether it set the variable."""
    if "JAX_PLATFORMS" in os.environ or "jax" in sys.modules:
        return False
    if importlib.util.find_spec("libtpu") is None:
        return False
    if _present(TPU_DEVICE_NODES) or _present(GPU_DEVICE_NODES):
        return False
    os.environ["JAX_PLATFORMS"] = "cpu"
    return True
