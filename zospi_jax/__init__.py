"""zospi-jax: Zeroth-Order Supervised Policy Improvement in JAX.

    from zospi_jax import Config, train
    result = train(Config(algo="zospi", total_steps=48_000))   # the default env; `zospi envs` lists all
    report = bench(Config(), against=("td3",))                  # what that costs here (zospi bench)
"""

import os

# MuJoCo picks its OpenGL backend when it is first imported (by brax, below); without a display
# its default (GLFW) cannot open a context, while EGL renders offscreen (``zospi_jax.analysis.render``).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from zospi_jax import quiet_imports  # noqa: E402

quiet_imports.install()  # mujoco.mjx's Warp lines, whenever MuJoCo is imported from now on
quiet_imports.skip_absent_tpu()  # libtpu's warnings where it is installed and no TPU (or GPU) is present

_EXPORTS = {
    "Config": "zospi_jax.config", "ConfigError": "zospi_jax.config", "HyperParams": "zospi_jax.config",
    "TrainResult": "zospi_jax.run.runner", "train": "zospi_jax.run.runner",
    "make_train": "zospi_jax.trainer", "make_trainer": "zospi_jax.trainer",
    "BenchReport": "zospi_jax.run.bench", "bench": "zospi_jax.run.bench",
}
"""What ``from zospi_jax import NAME`` gives, imported on first use (PEP 562): ``zospi --help``
then starts without importing jax, brax or the trainer."""

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'zospi_jax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
