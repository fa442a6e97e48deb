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
