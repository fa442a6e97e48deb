"""Holds back the two lines ``mujoco.mjx`` prints on standard output when NVIDIA Warp is missing
(``Failed to import warp: ...``, ``Failed to import mujoco_warp: ...``), whoever imports it and
whenever: ``import zospi_jax`` installs an import hook for ``mujoco.mjx.warp`` that runs that one
module with its standard output captured, drops exactly those lines and writes every other one
back. It costs nothing until MuJoCo is imported, so ``zospi --help`` starts without jax or brax;
an import of brax before ``zospi_jax`` has printed them already (import ``zospi_jax`` first)."""

from __future__ import annotations

import contextlib
import importlib.abc
import io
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
