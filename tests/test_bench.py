"""The benchmark scripts in their smallest settings on the CPU (their figures come from the GPU:
docs/benchmarks.md); these only check that every part runs and reports what it says."""

import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_training_step_benchmark_overhead_compile_and_profile_on_the_maze(tmp_path, capsys):
    from experiments import bench

    out = tmp_path / "bench.json"
    assert bench.main(["--envs", "four_solution_maze", "--num-envs", "8", "--iterations", "3", "--skip", "e2e",
                       "--small", "--profile-algos", "td3", "--profile-population", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    (overhead,) = report["overhead"]
    assert overhead["num_envs"] == 8 and overhead["overhead_ratio"] > 0
    assert report["compile"][0]["compile_s"] > 0
    (profile,) = report["profile"]
    assert profile["population"] == 2 and profile["updates_per_step"] == 8
    ms = profile["iteration_ms"]
    assert set(ms) == {"full", "no_updates", "updates", "sampling", "physics"} and all(v > 0 for v in ms.values())
    np.testing.assert_allclose(profile["predicted_300k_s"], ms["full"] / 1e3 * 300_000 / 8)
    printed = capsys.readouterr().out
    assert "overhead  four_solution_maze envs=    8" in printed and "profile   four_solution_maze    td3" in printed


def test_overhead_row_splits_the_added_time_and_judges_the_target_from_1024_envs(tmp_path, capsys):
    from experiments import bench

    out = tmp_path / "bench.json"
    assert bench.main(["--envs", "four_solution_maze", "--num-envs", "8", "1024", "--iterations", "3",
                       "--skip", "e2e", "compile", "profile", "--small", "--overhead-parts", "--out", str(out)]) == 0
    small, large = json.loads(out.read_text())["overhead"]
    assert small["target_met"] is None  # the target is set at 1024+ envs only
    import jax

    from envs import make_env

    reset = make_env("four_solution_maze").env.reset(jax.random.PRNGKey(0))
    assert small["env_state_arrays"] == large["env_state_arrays"] == len(jax.tree.leaves(reset))
    assert small["env_state_bytes_per_env"] == sum(x.nbytes for x in jax.tree.leaves(reset))
    assert large["target_met"] == (large["overhead_ratio"] <= bench.OVERHEAD_TARGET)
    for row in (small, large):
        ms = row["step_ms"]
        assert set(ms) == {"physics", "autoreset", "autoreset_refresh", "train_step"} and all(v > 0 for v in ms.values())
        np.testing.assert_allclose(row["added_ms_per_step"], ms["train_step"] - ms["physics"])
        np.testing.assert_allclose(row["overhead_ratio"], ms["train_step"] / ms["physics"])
        assert row["pool_draw_ms"] > 0 and row["reset_refresh"] == 16
    printed = capsys.readouterr().out
    verdict = "met" if large["target_met"] else "MISSED"
    assert "envs= 1024" in printed and f"target <= 1.10: {verdict}" in printed
    assert printed.count("target <= 1.10") == 1 and printed.count("+ pool redraw") == 2
    assert printed.count("one pool draw alone") == 2


def test_overhead_parts_redraw_the_reset_pool_only_when_asked():
    import jax

    from experiments import bench
    from zospi_jax import Config
    from zospi_jax.training import make_trainer

    trainer = make_trainer(Config(env="four_solution_maze", num_envs=4, reset_refresh=2, **bench.SMALL_NETWORKS))
    state = trainer.init(jax.random.PRNGKey(0), trainer.config.hyperparams())
    before = jax.tree.leaves(state.reset_pool)
    for refresh in (False, True):
        _, pool = jax.jit(bench.autoreset_steps(trainer, 4, refresh))(state.env_state, state.reset_pool,
                                                                       jax.random.PRNGKey(1))
        same = all(np.array_equal(a, b) for a, b in zip(before, jax.tree.leaves(pool)))
        assert same != refresh


def test_update_benchmark_prints_the_ratio_and_the_scoring_share(tmp_path, capsys):
    from experiments import bench_updates

    rows = []
    for population, dtype in ((1, "float32"), (2, "bfloat16")):
        out = tmp_path / f"updates{population}.json"
        assert bench_updates.main(["--batch", "16", "--candidates", "5", "--population", str(population), "--hidden",
                                   "8", "--score-dtype", dtype, "--updates", "3", "--repeats", "1",
                                   "--out", str(out)]) == 0
        rows += json.loads(out.read_text())["rows"]
    assert [(r["population"], r["score_dtype"]) for r in rows] == [(1, "float32"), (2, "bfloat16")]
    for r in rows:
        assert r["zospi_updates_per_s"] > 0 and r["td3_updates_per_s"] > 0
        np.testing.assert_allclose(r["zospi_over_td3_time"], r["td3_updates_per_s"] / r["zospi_updates_per_s"])
    assert 0 < rows[0]["scoring_fraction"] and np.isnan(rows[1]["scoring_fraction"])  # scoring: population 1 only
    assert "ZOSPI/TD3" in capsys.readouterr().out


def test_end_to_end_reports_a_missing_peer_and_compares_per_agent_time(monkeypatch, capsys):
    from experiments import bench

    def missing():
        raise ModuleNotFoundError("No module named 'decorator'")

    monkeypatch.setattr(bench, "rejax_td3_class", missing)
    skipped = bench.e2e_rejax_td3(100, 1, "mjx")
    assert skipped["skipped"] == "ModuleNotFoundError: No module named 'decorator'"
    assert "td3 (rejax) skipped" in capsys.readouterr().err

    def row(method, population, per_agent):
        return dict(method=method, population=population, steps=100, run_s_per_agent=per_agent)

    rows = [row("zospi (zospi-jax)", 1, 46.9), row("td3 (rejax)", 1, 50.8),
            row("zospi (zospi-jax)", 64, 3.0), row("td3 (rejax)", 64, 2.0), skipped | {"population": 8},
            row("zospi (zospi-jax)", 8, 1.0), row("td3 (zospi-jax)", 64, 1.0)]
    comparisons = bench.e2e_comparisons(rows)
    assert [(c["population"], c["target_met"]) for c in comparisons] == [(1, True), (64, False)]
    np.testing.assert_allclose([c["zospi_over_rejax_time"] for c in comparisons], [46.9 / 50.8, 1.5])
    assert "td3_over_rejax_time" not in comparisons[0]  # this project's TD3 did not run at population 1
    np.testing.assert_allclose(comparisons[1]["td3_over_rejax_time"], 0.5)
    assert bench.main(["--skip", "overhead", "compile", "profile", "--e2e-methods", "rejax",
                       "--e2e-population", "1"]) == 0
    assert "td3 (rejax) pop=  1 skipped: ModuleNotFoundError" in capsys.readouterr().out


def test_end_to_end_of_this_project_times_its_evaluation_apart():
    from experiments import bench

    row = bench.e2e_td3(64, 2, "mjx", time_evaluation=True, env="four_solution_maze", sizes=bench.SMALL_NETWORKS)
    assert row["method"] == "td3 (zospi-jax)" and row["population"] == 2 and row["steps"] == 64
    assert row["run_s"] > 0 and row["eval_s"] > 0 and np.isfinite(row["final_return"])
    np.testing.assert_allclose(row["run_s_per_agent"], row["run_s"] / 2)
    assert "eval_s" not in bench.e2e_td3(64, 1, "mjx", env="four_solution_maze", sizes=bench.SMALL_NETWORKS)


def test_scoring_benchmark_times_both_paths_and_prints_the_ratio(tmp_path, capsys):
    from experiments import bench_scoring

    out = tmp_path / "scoring.json"
    assert bench_scoring.main(["--tasks", "maze", "humanoid", "--batch", "4", "--candidates", "5", "--hidden", "8",
                               "--dtype", "float32", "bfloat16", "--calls", "2", "--repeats", "1",
                               "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["task"], r["obs_size"], r["dtype"]) for r in rows] == [
        ("maze", 2, "float32"), ("humanoid", 244, "float32"), ("maze", 2, "bfloat16"), ("humanoid", 244, "bfloat16")]
    for r in rows:
        assert r["repeated_ms"] > 0 and r["split_ms"] > 0
        np.testing.assert_allclose(r["repeated_over_split"], r["repeated_ms"] / r["split_ms"])
    assert "| humanoid | 244 | 17 | bfloat16 |" in capsys.readouterr().out
