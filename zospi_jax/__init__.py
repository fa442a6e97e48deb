"""zospi-jax: Zeroth-Order Supervised Policy Improvement in JAX.

    from zospi_jax import Config, train
    result = train(Config(algo="zospi", total_steps=48_000))   # the default env; `zospi envs` lists all
"""

from zospi_jax.config import Config, ConfigError, HyperParams
from zospi_jax.runner import TrainResult, train
from zospi_jax.training import make_train, make_trainer

__all__ = ["Config", "ConfigError", "HyperParams", "TrainResult", "train", "make_train", "make_trainer"]
