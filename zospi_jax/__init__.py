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


def _envs_from_a_checkout() -> None:
    """``zospi_jax.envs`` is the repository's top-level ``envs/`` folder, installed under this name
    (pyproject.toml's ``package-dir``). Run from a checkout that is not installed (``PYTHONPATH``
    at the repository), it is loaded from ``envs/`` beside this package, under the same name."""
    import importlib.machinery
    import importlib.util
    import sys
    from pathlib import Path

    if "zospi_jax.envs" in sys.modules or importlib.machinery.PathFinder.find_spec("zospi_jax.envs", __path__):
        return
    for finder in sys.meta_path:  # an editable install's finder knows the mapping
        if finder is not importlib.machinery.PathFinder and hasattr(finder, "find_spec"):
            try:
                if finder.find_spec("zospi_jax.envs", __path__):
                    return
            except (ImportError, ValueError, TypeError):
                continue
    folder = Path(__file__).resolve().parent.parent / "envs"
    if not (folder / "__init__.py").is_file():
        return  # nothing to map: the import of zospi_jax.envs will say it is missing
    spec = importlib.util.spec_from_file_location("zospi_jax.envs", folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["zospi_jax.envs"] = module
    spec.loader.exec_module(module)
    globals()["envs"] = module  # as an import would bind it on the package


_envs_from_a_checkout()

from zospi_jax.config import Config, ConfigError, HyperParams  # noqa: E402
from zospi_jax.run.runner import TrainResult, train  # noqa: E402
from zospi_jax.core.training import make_train, make_trainer  # noqa: E402
from zospi_jax.run.bench import BenchReport, bench  # noqa: E402

__all__ = ["BenchReport", "Config", "ConfigError", "HyperParams", "TrainResult", "bench", "train", "make_train",
           "make_trainer"]
