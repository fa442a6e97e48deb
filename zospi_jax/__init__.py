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

from zospi_jax.config import Config, ConfigError, HyperParams  # noqa: E402
from zospi_jax.run.runner import TrainResult, train  # noqa: E402
from zospi_jax.core.training import make_train, make_trainer  # noqa: E402
from zospi_jax.run.bench import BenchReport, bench  # noqa: E402

__all__ = ["BenchReport", "Config", "ConfigError", "HyperParams", "TrainResult", "bench", "train", "make_train",
           "make_trainer"]
