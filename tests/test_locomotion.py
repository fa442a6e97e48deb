"""Brax/MJX tasks on the CPU, a few steps each (the real runs are on the GPU: docs/benchmarks.md).

Compiling MJX's step for one task costs 40-100 s on this 2-core CPU (humanoid 100 s) against
12-20 s for brax's positional pipeline, so each task is stepped with ``positional`` here and the
MJX backend (the default) is exercised end to end on hopper by the locomotion script's test.
"""

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import BRAX_ENVS, make_env

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize("name", BRAX_ENVS)
def test_every_brax_task_resets_and_steps_in_batch(name):
    info = make_env(name, backend="positional")
    env = info.env
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(jax.vmap(env.step))
    for _ in range(2):
        states = step(states, jnp.zeros((2, env.action_size)))
    assert states.obs.shape == (2, env.observation_size)
    assert np.all(np.isfinite(np.asarray(states.obs)))
    assert np.all(np.asarray(states.info["steps"]) == 2)
    assert info.episode_length == 1000


@pytest.mark.slow
def test_locomotion_script_smallest_setting(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "locomotion.py"), "--out", str(tmp_path),
                           "--tasks", "hopper", "--algos", "zospi", "--steps", "32", "--eval-every", "16", "--seeds",
                           "2", "--smoke"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads((tmp_path / "runs" / "hopper-zospi.json").read_text())
    assert np.asarray(run["returns"]).shape == (2, 2) and run["steps"] == [16, 32]
    assert run["config"]["backend"] == "mjx"
    assert "| hopper | 32 | 2 |" in (tmp_path / "table.md").read_text()
    assert "not run" in (tmp_path / "table.md").read_text()  # TD3 was not asked for
    assert (tmp_path / "curves-hopper.png").stat().st_size > 0
