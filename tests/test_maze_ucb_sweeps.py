"""The maze re-test's sweep files load and hold the grid they promise."""

from pathlib import Path

import pytest

from zospi_jax.run.population import group_members
from zospi_jax.run.sweep import load_sweep

SWEEPS = Path(__file__).parents[1] / "experiments" / "sweeps"


@pytest.mark.parametrize("name,steps,seeds", [("maze_ucb", 300_000, 5), ("maze_ucb_prune", 60_000, 2)])
def test_maze_ucb_sweeps_load(name, steps, seeds):
    sweep = load_sweep(SWEEPS / f"{name}.yaml")
    assert len(sweep.members) == 4 * 2 * 2 * seeds
    settings = {(m.config.algo_settings.phi, m.config.algo_settings.ensemble_size, m.config.algo_settings.mask_prob) for m in sweep.members}
    assert settings == {(p, k, q) for p in (0.5, 1.0, 2.0, 4.0) for k in (5, 10) for q in (0.5, 0.8)}
    for m in sweep.members:
        c = m.config
        assert (c.algo, c.env, c.env_settings.get("size", 32), c.total_steps) == ("zospi_ucb", "four_solution_maze", 32, steps)
    assert sorted({m.seed for m in sweep.members}) == list(range(seeds))
    assert len(group_members([m.config for m in sweep.members])) == 2  # one compiled group per K
