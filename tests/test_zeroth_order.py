"""experiments/zeroth_order.py at its smoke size: cells, diagnostics curves, the table."""

import pytest

from experiments.common import ScriptError
from experiments.zeroth_order import Args, cell_config, main, read_cells


def test_cells_vary_only_n_global_and_the_algorithm():
    configs = {c: cell_config(c, Args()) for c in ("td3", "zospi-global0", "zospi-global200")}
    assert configs["zospi-global0"].algo_settings.n_global == 0 and configs["zospi-global200"].algo_settings.n_global == 200
    assert {c.algo_settings.n_local for c in configs.values() if c.algo != "td3"} == {50} and configs["td3"].algo == "td3"
    assert configs["td3"].algo_kwargs == ()  # the zospi settings of the base do not reach td3
    assert configs["td3"].updates_per_step == configs["td3"].num_envs  # one update per interaction


def test_zeroth_order_script_records_where_the_winners_came_from(tmp_path):
    with pytest.raises(ScriptError, match="unknown nope"):
        main(Args(out=tmp_path, cells=("nope",)))
    table = main(Args(out=tmp_path, cells=("td3", "zospi-global10"), seeds=2, smoke=True))
    cells = read_cells(tmp_path)
    assert [c["cell"] for c in cells] == ["td3", "zospi-global10"]
    wins = cells[1]["curves"]["zo_from_global"]
    assert len(wins) == 2 and len(wins[0]) == len(cells[1]["env_steps"])
    assert "zo_from_global" not in cells[0]["curves"] and "q_gap" in cells[0]["curves"]
    row = [line for line in table.splitlines() if line.startswith("| zospi-global10")][0]
    assert row.split("|")[2].strip().endswith("]") and (tmp_path / "curves.png").stat().st_size > 0


def test_maze_study_records_each_seeds_nearest_region_fraction(tmp_path):
    configs = {c: cell_config(c, Args(study="maze")) for c in ("td3", "zospi-global0", "zospi-global200", "zospi_ucb",
                                                             "zospi-actor2", "zospi-global50")}
    assert {c.total_steps for c in configs.values()} == {100_000}
    assert {c.algo_settings.n_local for c in configs.values() if c.algo != "td3"} == {50}
    assert configs["zospi-global200"].algo_settings.n_global == 200 and configs["zospi_ucb"].algo == "zospi_ucb"
    assert configs["zospi-global0"].updates_per_step == 2 and configs["zospi-global0"].env == "four_solution_maze"
    schedule = {c: (configs[c].algo_settings.actor_every, configs[c].algo_settings.target_every) for c in configs}
    assert schedule["zospi-actor2"] == schedule["td3"] == (2, 2)  # TD3's critic updates, actor steps and targets
    assert schedule["zospi-global50"] == (1, 2) and schedule["zospi_ucb"] == (1, 1)
    assert configs["zospi-actor2"].with_settings(actor_every=1) == configs["zospi-global50"]
    with pytest.raises(ScriptError, match="cells of --study maze"):
        main(Args(out=tmp_path, study="maze", cells=("zospi-ucb",)))
    table = main(Args(out=tmp_path, study="maze", cells=("zospi_ucb", "td3"), seeds=2, smoke=True))
    td3, cell = read_cells(tmp_path)
    assert len(cell["nearest_region_fraction"]) == 2 and all(0 <= f <= 1 for f in cell["nearest_region_fraction"])
    assert "ucb_bonus_share" in cell["curves"] and "nearest-region fraction" in table.splitlines()[0]
    # P(fraction > TD3's) from the seeds' fractions, "-" on TD3's own row.
    from zospi_jax.analysis.stats import probability_of_improvement
    assert "P(fraction > TD3's)" in table.splitlines()[0]
    rows = {line.split("|")[1].strip(): line.split("|") for line in table.splitlines()[2:]}
    p = probability_of_improvement([cell["nearest_region_fraction"]], [td3["nearest_region_fraction"]])
    assert rows["td3"][3].strip() == "-" and rows["zospi_ucb"][3].strip().startswith(f"{p:.2f} [")
    assert (tmp_path / "curves.png").stat().st_size > 0 and (tmp_path / "diagnostics.png").stat().st_size > 0


def test_probe_study_trains_each_variant_from_its_preset_at_one_update_per_interaction(tmp_path):
    configs = {c: cell_config(c, Args(study="probes")) for c in ("zospi-narrow_far", "authors-two_peak", "sac-two_peak",
                                                                 "refine-narrow_far")}
    for config in configs.values():
        assert (config.updates_per_step, config.num_envs, config.batch_size, config.actor_hidden) == (20, 20, 32, (32, 32))
    assert configs["authors-two_peak"].algo_settings.perturb_hidden == "32x32"
    assert configs["authors-two_peak"].algo_settings.perturb_phi == 0.05 and configs["authors-two_peak"].algo_settings.zo_mask
    assert configs["refine-narrow_far"].algo_settings.zo_search == "refine" and configs["sac-two_peak"].algo == "sac"
    assert configs["zospi-narrow_far"].env == "probe_narrow_far"
    table = main(Args(out=tmp_path, study="probes", cells=("authors-narrow_far",), seeds=2, smoke=True))
    (cell,) = read_cells(tmp_path)
    assert cell["cell"] == "authors-narrow_far" and "zo_from_global" in cell["curves"]
    assert "found the optimum" in table.splitlines()[0]
    from zospi_jax.envs import make_env

    assert cell["threshold"] == pytest.approx(float(make_env("probe_narrow_far").raw.success_return(0.025)))
