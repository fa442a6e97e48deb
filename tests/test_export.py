"""The whole training chunk lowers for TPU and CUDA on this CPU (``jax.export``), so nothing
TPU- or GPU-hostile (host callbacks, float64, a backend's custom calls) slips into the jitted
step: the maze with ZOSPI-UCB (the ensemble and the bootstrap masks). MJX hopper with ZOSPI and the
MJX solver settings recommended for TPU (CG, sparse Jacobian) is lowered and compiled for a TPU
chip by tests/test_tpu.py."""

import re

import jax
import pytest
from jax import export

from zospi_jax import Config
from zospi_jax.trainer import make_trainer

TINY = dict(total_steps=16, eval_every=8, num_envs=2, batch_size=4, buffer_size=64, start_steps=4, eval_episodes=1,
            actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2, ensemble_size=2, updates_per_step=1)
CASES = {
    "maze-zospi_ucb": dict(env="four_solution_maze", algo="zospi_ucb", env_kwargs={"size": 4}),
}
"""MJX hopper's chunk is lowered for the TPU it compiles for, and checked the same way, by
tests/test_tpu.py (tracing MJX's physics costs 15-25 s a program on 2 cores)."""


@pytest.mark.parametrize("case", list(CASES))
def test_training_chunk_lowers_for_tpu_and_cuda(case):
    config = Config.from_dict({**TINY, **CASES[case]}, drop_foreign=True)  # TINY serves both algorithms
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), hp)
    # One export for both platforms (traced once): a module that runs on either.
    exported = export.export(jax.jit(trainer.train_chunk), platforms=("tpu", "cuda"))(state, hp)
    assert exported.platforms == ("tpu", "cuda")
    module = exported.mlir_module()
    targets = set(re.findall(r'call_target_name = "([^"]+)"', module))
    assert not {t for t in targets if "callback" in t.lower()}, targets  # no host round trips
    assert not targets - {"Sharding", "SPMDFullToShardShape", "SPMDShardToFullShape"}, targets
    assert "f64" not in module  # TPUs have no native float64
    assert "stablehlo.while" in module  # the scan over iterations stayed a loop
