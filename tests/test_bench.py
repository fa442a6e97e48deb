"""The benchmark scripts: their arithmetic, targets and tables on fake timers with known costs, one
small real run each (it runs end to end and writes its JSON), and every flag bench_all.sh passes.
Their figures come from the GPU (docs/benchmarks.md)."""

import json
import os
import subprocess
from pathlib import Path

import jax
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MAZE = "four_solution_maze"


def _width(args) -> int:
    """Envs of a timed call: the leading axis of its env state (or of the state's env state)."""
    return jax.tree.leaves(getattr(args[0], "env_state", args[0]))[0].shape[0]


def fake_best_time(seconds):
    """A ``best_time`` that runs nothing: a call of the program named N costs ``seconds(N, args)``."""
    def best_time(fn, *args, repeats=3, clock=None):
        return seconds(fn.__name__, args)

    return best_time


def fake_best_times(seconds):
    """``best_times`` on ``fake_best_time``'s costs."""
    def best_times(calls, repeats=3, clock=None):
        return {name: seconds(fn.__name__, args) for name, (fn, args) in calls.items()}

    return best_times


class FakeClock:
    """``time.perf_counter`` that moves only when the test moves it, or by ``tick`` seconds after
    every reading (then every interval between two readings is ``tick``)."""

    def __init__(self, tick: float = 0.0):
        self.now, self.tick = 1000.0, tick

    def perf_counter(self):
        self.now += self.tick
        return self.now - self.tick


def test_best_time_is_the_fastest_call_after_the_warm_up(monkeypatch):
    from experiments import common
    from zospi_jax.run.bench import best_time

    clock = FakeClock()
    costs = iter([1.0, 3.0, 2.0, 4.0])  # the warm-up (compile) call first: the fastest here, and not counted

    def call():
        clock.now += next(costs)
        return np.zeros(())

    assert best_time(call, repeats=3, clock=clock.perf_counter) == 2.0
    monkeypatch.setattr(common, "time", clock)
    costs = iter([0.25])
    assert common.timed(call) == (0.25, 0.0)


def test_training_step_benchmark_runs_every_part_on_the_maze(tmp_path, capsys):
    from zospi_jax.envs import make_env
    from experiments import bench

    out = tmp_path / "bench.json"
    assert bench.main(["--envs", MAZE, "--num-envs", "8", "--iterations", "3", "--skip", "e2e", "--small",
                       "--overhead-parts", "--profile-algos", "td3", "--profile-population", "2",
                       "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["args"]["num_envs"] == [8] and report["provenance"]["versions"] == report["versions"]
    (row,) = report["overhead"]
    assert set(row["step_ms"]) == {"physics", "autoreset", "autoreset_refresh", "train_step"}
    reset = make_env(MAZE).env.reset(jax.random.PRNGKey(0))
    assert row["env_state_arrays"] == len(jax.tree.leaves(reset))
    assert row["env_state_bytes_per_env"] == sum(x.nbytes for x in jax.tree.leaves(reset))
    assert row["target_met"] is None and row["reset_refresh"] == 16  # the target is set at 1024+ envs only
    assert [c["env"] for c in report["compile"]] == [MAZE]
    (profile,) = report["profile"]
    assert (profile["population"], profile["updates_per_step"]) == (2, 8)
    assert set(profile["iteration_ms"]) == {"full", "no_updates", "updates", "sampling", "physics"}
    printed = capsys.readouterr().out
    assert f"overhead  {MAZE} envs=    8" in printed and f"profile   {MAZE}    td3" in printed


# Seconds per vectorised step of each program, by its name and the number of envs.
OVERHEAD_MS = {8: dict(bare=1.0, autoreset=1.2, autoreset_refresh=1.3, train_steps=1.5),
               1024: dict(bare=2.0, autoreset=2.05, autoreset_refresh=2.08, train_steps=2.1)}
PROFILE_MS = dict(full=10.0, no_updates=4.0, updates=5.5, sampling=1.0, bare=2.0)  # per iteration
PROFILE_PART = dict(step="full", collect="no_updates", learn="updates", sampling="sampling", bare="bare")
"""zospi_jax.run.bench.time_parts' program names and the profile's."""
POOL_DRAW_MS = 0.8


def test_training_step_benchmark_figures_from_known_costs(tmp_path, capsys, monkeypatch):
    from experiments import bench

    iterations = 4

    def seconds(name, args):
        if name == "redraw_pool":
            return POOL_DRAW_MS / 1e3
        width = _width(args)  # the profile's programs run 2 members (or 2 x 1 envs): the width of PROFILE_MS
        if width == 2:
            return PROFILE_MS[PROFILE_PART[name]] / 1e3 * iterations
        return OVERHEAD_MS[width][name] / 1e3 * iterations

    import importlib

    monkeypatch.setattr(bench, "best_time", fake_best_time(seconds))
    # The profile's parts time in zospi_jax.run.bench (the module: the package's `bench` is the function).
    monkeypatch.setattr(importlib.import_module("zospi_jax.run.bench"), "best_times", fake_best_times(seconds))
    monkeypatch.setattr(bench, "OVERHEAD_TARGET_MIN_ENVS", 8)  # judged at both widths: one misses, one meets
    out = tmp_path / "bench.json"
    assert bench.main(["--envs", MAZE, "--num-envs", "8", "1024", "--iterations", str(iterations), "--skip", "e2e",
                       "compile", "--small", "--overhead-parts", "--profile-algos", "td3", "--profile-envs", "1",
                       "--profile-updates", "3", "--profile-population", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    small, large = report["overhead"]
    for row, n, ratio, verdict in ((small, 8, 1.5, False), (large, 1024, 1.05, True)):
        ms = OVERHEAD_MS[n]
        assert row["num_envs"] == n and row["target_met"] is verdict
        assert row["overhead_ratio"] == pytest.approx(ratio)
        assert row["added_ms_per_step"] == pytest.approx(ms["train_steps"] - ms["bare"])
        assert row["train_step_env_steps_per_s"] == pytest.approx(n / ms["train_steps"] * 1e3)
        assert row["bare_env_steps_per_s"] == pytest.approx(n / ms["bare"] * 1e3)
        assert row["step_ms"] == pytest.approx(dict(physics=ms["bare"], autoreset=ms["autoreset"],
                                                    autoreset_refresh=ms["autoreset_refresh"],
                                                    train_step=ms["train_steps"]))
        assert row["pool_draw_ms"] == pytest.approx(POOL_DRAW_MS)
    (profile,) = report["profile"]
    assert profile["iteration_ms"] == pytest.approx({"physics" if k == "bare" else k: v for k, v in PROFILE_MS.items()})
    assert profile["fraction_of_full"] == pytest.approx(dict(no_updates=0.4, updates=0.55, sampling=0.1, physics=0.2))
    assert profile["predicted_300k_s"] == pytest.approx(0.010 * 300_000 / 1)

    lines = capsys.readouterr().out.splitlines()
    table = lines[lines.index("") + 1:]  # the JSON rows are printed first, the table after a blank line
    pad = " " * 22  # under "overhead  " and the 12-wide env column
    assert table[1:] == [
        (f"overhead  {MAZE} envs=    8  train step        5333 steps/s  bare        8000 steps/s  ratio 1.500 "
         "(+0.500 ms/step)  target <= 1.10: MISSED"),
        (f"{pad} ms/step: physics 1.000, + reset-pool select +0.200, + pool redraw +0.100, "
         "+ acting/insert/bookkeeping +0.200 = training step 1.500"),
        f"{pad} one pool draw alone: 0.800 ms, every 16 steps = 0.050 ms/step",
        (f"overhead  {MAZE} envs= 1024  train step      487619 steps/s  bare      512000 steps/s  ratio 1.050 "
         "(+0.100 ms/step)  target <= 1.10: met"),
        (f"{pad} ms/step: physics 2.000, + reset-pool select +0.050, + pool redraw +0.030, "
         "+ acting/insert/bookkeeping +0.020 = training step 2.100"),
        f"{pad} one pool draw alone: 0.800 ms, every 16 steps = 0.050 ms/step",
        (f"profile   {MAZE}    td3 1 envs x2 3 upd/iter: 10.00 ms/iter = physics 20%, acting+insert 20%, "
         "updates 55% (sampling 10%); 300k steps ~3000 s"),
    ]


def test_overhead_parts_redraw_the_reset_pool_only_when_asked():
    from experiments import bench
    from zospi_jax import Config
    from zospi_jax.trainer import make_trainer

    trainer = make_trainer(Config.from_dict(dict(env=MAZE, num_envs=4, reset_refresh=2, **bench.SMALL_NETWORKS)))
    state = trainer.init(jax.random.PRNGKey(0), trainer.config.hyperparams())
    before = jax.tree.leaves(state.reset_pool)
    for refresh in (False, True):
        _, pool = jax.jit(bench.autoreset_steps(trainer, 4, refresh))(state.env_state, state.reset_pool,
                                                                       jax.random.PRNGKey(1))
        same = all(np.array_equal(a, b) for a, b in zip(before, jax.tree.leaves(pool)))
        assert same != refresh


def test_end_to_end_of_this_project_on_known_run_and_evaluation_times(monkeypatch):
    from experiments import bench

    monkeypatch.setattr(bench, "time", FakeClock(tick=1.5))  # the compile: one interval
    monkeypatch.setattr(bench, "timed", lambda fn, *args: (6.0, fn(*args)))  # trains for real, "takes" 6 s
    monkeypatch.setattr(bench, "best_time", fake_best_time(lambda name, args: {"evaluate": 0.75}[name]))
    row = bench.e2e_td3(64, 2, "mjx", time_evaluation=True, env=MAZE, sizes=bench.SMALL_NETWORKS)
    assert {k: row[k] for k in ("method", "population", "steps", "compile_s", "run_s", "run_s_per_agent",
                                "eval_s")} == dict(method="td3 (zospi-jax)", population=2, steps=64, compile_s=1.5,
                                                   run_s=6.0, run_s_per_agent=3.0, eval_s=0.75)
    assert np.isfinite(row["final_return"])


def test_end_to_end_compares_per_agent_time_and_reports_a_missing_peer(tmp_path, monkeypatch, capsys):
    from experiments import bench

    def row(method, population, per_agent):
        return dict(method=method, population=population, steps=100, run_s_per_agent=per_agent)

    skipped = dict(method="td3 (rejax)", population=8, steps=100, skipped="ImportError")
    rows = [row("zospi (zospi-jax)", 1, 46.9), row("td3 (rejax)", 1, 50.8),
            row("zospi (zospi-jax)", 64, 3.0), row("td3 (rejax)", 64, 2.0), skipped,
            row("zospi (zospi-jax)", 8, 1.0), row("td3 (zospi-jax)", 64, 1.0)]
    comparisons = bench.e2e_comparisons(rows)
    assert [(c["population"], c["target_met"]) for c in comparisons] == [(1, True), (64, False)]
    np.testing.assert_allclose([c["zospi_over_rejax_time"] for c in comparisons], [46.9 / 50.8, 1.5])
    assert "td3_over_rejax_time" not in comparisons[0]  # this project's TD3 did not run at population 1
    np.testing.assert_allclose(comparisons[1]["td3_over_rejax_time"], 0.5)

    def missing():
        raise ModuleNotFoundError("No module named 'decorator'")

    monkeypatch.setattr(bench, "rejax_td3_class", missing)
    assert bench.e2e_rejax_td3(100, 1, "mjx")["skipped"] == "ModuleNotFoundError: No module named 'decorator'"
    assert "td3 (rejax) skipped" in capsys.readouterr().err

    per_agent = {"zospi": 2.0, "td3": 3.0, "rejax": 4.0}  # seconds per agent; rejax is missing at population 1
    methods = {"zospi": "zospi (zospi-jax)", "td3": "td3 (zospi-jax)", "rejax": "td3 (rejax)"}

    def fake_method(name):
        def run(steps, population, backend, time_evaluation=False):
            if name == "rejax" and population == 1:
                return real_rejax(steps, population, backend)
            seconds = per_agent[name] * population
            return dict(method=methods[name], population=population, steps=steps, compile_s=1.0, run_s=seconds,
                        run_s_per_agent=seconds / population, final_return=5.0)
        return run

    real_rejax = bench.e2e_rejax_td3
    monkeypatch.setattr(bench, "E2E_METHODS", {name: fake_method(name) for name in bench.E2E_METHODS})
    out = tmp_path / "e2e.json"
    assert bench.main(["--skip", "overhead", "compile", "profile", "--e2e-steps", "100", "--e2e-population", "1", "4",
                       "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["e2e_comparison"] == [dict(population=4, steps=100, zospi_over_rejax_time=0.5, target_met=True,
                                             td3_over_rejax_time=0.75)]
    printed = capsys.readouterr().out
    assert "e2e        zospi (zospi-jax) pop=  4 100 steps  run 8.0 s (2.00 s/agent)  compile 1.0 s  return 5" in printed
    assert "e2e              td3 (rejax) pop=  1 skipped: ModuleNotFoundError: No module named 'decorator'" in printed
    assert printed.count("ZOSPI/rejax") == 1  # population 1 has no peer, so no comparison
    assert ("ZOSPI/rejax TD3 time per agent, pop=  4 100 steps: 0.50 (target <= 1: met); "
            "this project's TD3/rejax TD3: 0.75") in printed


def test_update_benchmark_ratios_and_target_from_known_costs(tmp_path, capsys, monkeypatch):
    from experiments import bench_updates

    def per_update(algo, batch, candidates, population, updates, repeats, hidden, score_dtype="float32"):
        slow = 2.0 if jax.config.jax_default_matmul_precision == "highest" else 1.0
        return {"td3": 1e-3, "zospi": 1.25e-3 * slow if candidates == 101 else 0.5e-3}[algo] * batch / 256

    monkeypatch.setattr(bench_updates, "time_updates", per_update)
    monkeypatch.setattr(bench_updates, "time_scoring", lambda *a: 0.5e-3)
    out = tmp_path / "updates.json"
    assert bench_updates.main(["--batch", "256", "--candidates", "101", "11", "--population", "1", "2",
                               "--precision", "default", "highest", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    got = [(r["precision"], r["population"], r["candidates"], round(r["zospi_updates_per_s"], 6),
            round(r["td3_updates_per_s"], 6), round(r["zospi_over_td3_time"], 6), r["target_met"]) for r in rows]
    assert got == [("default", 1, 101, 800.0, 1000.0, 1.25, True), ("default", 1, 11, 2000.0, 1000.0, 0.5, None),
                   ("default", 2, 101, 800.0, 1000.0, 1.25, None), ("default", 2, 11, 2000.0, 1000.0, 0.5, None),
                   ("highest", 1, 101, 400.0, 1000.0, 2.5, False), ("highest", 1, 11, 2000.0, 1000.0, 0.5, None),
                   ("highest", 2, 101, 400.0, 1000.0, 2.5, None), ("highest", 2, 11, 2000.0, 1000.0, 0.5, None)]
    assert [r["scoring_fraction"] for r in rows[:2]] == [pytest.approx(0.4), pytest.approx(1.0)]
    assert np.isnan(rows[2]["scoring_fraction"])  # scoring is timed at population 1 only
    printed = capsys.readouterr().out
    assert "  default    1   256   101  float32        800.0     1000.0            1.25          0.40" in printed
    assert "  highest    2   256    11  float32       2000.0     1000.0            0.50           nan" in printed
    assert "target ZOSPI/TD3 <= 1.5x at batch 256, 101 candidates (default, float32): 1.25x met" in printed
    assert "target ZOSPI/TD3 <= 1.5x at batch 256, 101 candidates (highest, float32): 2.50x MISSED" in printed


def test_update_benchmark_runs_end_to_end_and_divides_by_calls_updates_and_agents(tmp_path, capsys, monkeypatch):
    from experiments import bench_updates

    # Every timed call "takes" 12 s, the fastest too: 12 / (3 updates x 2 agents) = 2 s per update.
    monkeypatch.setattr(bench_updates, "time", FakeClock(tick=12.0))
    out = tmp_path / "updates.json"
    assert bench_updates.main(["--batch", "16", "--candidates", "5", "--population", "2", "--hidden", "8",
                               "--updates", "3", "--repeats", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["hidden"] == 8 and report["provenance"]["command"]
    (row,) = report["rows"]
    assert (row["batch"], row["candidates"], row["population"], row["target_met"]) == (16, 5, 2, None)
    assert (row["zospi_updates_per_s"], row["td3_updates_per_s"], row["zospi_over_td3_time"]) == (0.5, 0.5, 1.0)
    assert np.isnan(row["scoring_fraction"]) and "ZOSPI/TD3" in capsys.readouterr().out
    # The scoring pass alone runs one agent: 12 / 3 updates.
    assert bench_updates.time_scoring(16, 5, updates=3, repeats=2, hidden=8, score_dtype="bfloat16") == 4.0


def test_scoring_benchmark_ratio_and_table_from_known_costs(tmp_path, capsys, monkeypatch):
    from experiments import bench_scoring

    per_call = {"repeated": 6e-3, "split": 2e-3}  # seconds per compiled call of --calls 2 scorings
    monkeypatch.setattr(bench_scoring, "best_time", fake_best_time(lambda name, args: per_call[name]))
    out = tmp_path / "scoring.json"
    assert bench_scoring.main(["--tasks", "maze", "ant", "--batch", "4", "--candidates", "5", "--hidden", "8",
                               "--calls", "2", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["task"], r["obs_size"], r["action_size"]) for r in rows] == [("maze", 2, 2), ("ant", 27, 8)]
    for r in rows:
        assert (r["repeated_ms"], r["split_ms"]) == pytest.approx((3.0, 1.0))
        assert r["repeated_over_split"] == pytest.approx(3.0)
    printed = capsys.readouterr().out
    assert "| maze | 2 | 2 | float32 | 3.000 | 1.000 | 3.00 |" in printed
    assert "| ant | 27 | 8 | float32 | 3.000 | 1.000 | 3.00 |" in printed


def test_scoring_benchmark_runs_end_to_end(tmp_path, capsys):
    from experiments import bench_scoring

    out = tmp_path / "scoring.json"
    assert bench_scoring.main(["--tasks", "maze", "humanoid", "--batch", "4", "--candidates", "5", "--hidden", "8",
                               "--dtype", "float32", "bfloat16", "--calls", "2", "--repeats", "1",
                               "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["task"], r["obs_size"], r["dtype"]) for r in rows] == [
        ("maze", 2, "float32"), ("humanoid", 244, "float32"), ("maze", 2, "bfloat16"), ("humanoid", 244, "bfloat16")]
    assert "| humanoid | 244 | 17 | bfloat16 |" in capsys.readouterr().out


@pytest.mark.parametrize("module, argv, message", [
    ("bench", ["--num-envs", "8", "0"], "--num-envs must be positive, got 0"),
    ("bench", ["--profile-updates", "-1"], "--profile-updates must be positive, got -1"),
    ("bench_updates", ["--candidates", "1"], "--candidates must be at least 2"),
    ("bench_scoring", ["--calls", "0"], "--calls must be positive, got 0"),
    ("bench_population", ["--total-steps", "10", "--small"], "--total-steps 10: batch_size (32) must not exceed"),
    ("fig1c_sampling_range", ["--seeds", "0"], "--seeds must be positive, got 0"),
])
def test_bad_values_are_one_error_line_and_status_2(module, argv, message, tmp_path, capsys):
    import importlib

    script = importlib.import_module(f"experiments.{module}")
    with pytest.raises(SystemExit) as exit_:
        script.main([*argv, "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"experiments.{module}: error: {message}")
    assert not (tmp_path / "out").exists()


def test_every_flag_of_the_gpu_benchmark_pass_parses(tmp_path):
    """bench_all.sh's every part run with a ``python3`` that records its arguments; each script's
    dataclass must parse them."""
    import importlib

    import tyro

    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "python3").write_text('#!/usr/bin/env bash\nprintf "%s\\t" "$@" >> "$CALLS"; echo >> "$CALLS"\n')
    (fake / "python3").chmod(0o755)
    calls = tmp_path / "calls.txt"
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "CALLS": str(calls), "OUT": str(tmp_path / "out"),
           "OVERHEAD_PARTS": "1", "PROFILE_ALGOS": "zospi td3", "LOCO_REWARD_TERMS": "1", "LOCO_CHECKPOINT": "1",
           "LOCO_RESUME": "1", "LOCO_MAX_CHUNKS": "2"}
    parts = ["updates", "scoring", "split", "overhead", "profile", "e2e", "maze", "locomotion", "population"]
    subprocess.run(["bash", str(ROOT / "experiments/gpu/bench_all.sh"), *parts], env=env, cwd=tmp_path, check=True,
                   capture_output=True)
    argvs = [line.rstrip("\t").split("\t") for line in calls.read_text().splitlines()]
    modules = [argv[1] for argv in argvs]
    assert modules == ["experiments." + m for m in ("bench_updates", "bench_updates", "bench_updates",
                                                    "bench_updates", "bench_scoring", "bench", "bench", "bench",
                                                    "maze_experiment", "locomotion", "bench_population")]
    for argv in argvs:
        assert argv[0] == "-m"
        tyro.cli(importlib.import_module(argv[1]).Args, args=argv[2:])
