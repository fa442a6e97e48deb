"""The sweep launcher (resume, tidy CSV, figures, two processes) and the experiment scripts."""

import csv
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import zospi_jax.run.population as population
from zospi_jax import Config
from zospi_jax.run.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
TINY = """
name: tiny
base: {total_steps: 800, eval_every: 400, start_steps: 400, eval_episodes: 4, env_kwargs: {size: 8}, batch_size: 32,
       n_global: 4, actor_hidden: [16], critic_hidden: [16], updates_per_step: 1}
seeds: [0, 1]
grid: {local_std: [0.2]}
variants:
  - {label: four-local, n_local: 4}
  - {label: two-local, n_local: 2}
"""


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "tiny.yaml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def full_run(sweep_file, tmp_path_factory):
    """The sweep run once, uninterrupted: the reference folder."""
    return run_sweep(sweep_file, tmp_path_factory.mktemp("full") / "out", progress=False)


def _rows(folder):
    return list(csv.DictReader((folder / "results.csv").open()))


@pytest.mark.slow
def test_an_interrupted_sweep_resumes_without_redoing_members(sweep_file, full_run, tmp_path, monkeypatch):
    real = population.train_group
    calls = []

    def killed_at_second_call(configs, **kw):
        if calls:
            raise KeyboardInterrupt
        calls.append([(c.algo_settings.n_local, c.seed) for c in configs])
        return real(configs, **kw)

    out = tmp_path / "out"
    monkeypatch.setattr(population, "train_group", killed_at_second_call)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep_file, out, progress=False)
    assert calls == [[(4, 0), (4, 1)]]
    assert sorted(p.name for p in (out / "members").iterdir()) == ["s000-seed0.csv", "s000-seed1.csv"]
    assert not (out / "results.csv").exists()

    resumed = []
    monkeypatch.setattr(population, "train_group",
                        lambda configs, **kw: resumed.append([(c.algo_settings.n_local, c.seed) for c in configs]) or real(configs, **kw))
    run_sweep(sweep_file, out, progress=False)
    assert resumed == [[(2, 0), (2, 1)]]  # only the missing group, as one call
    assert (out / "results.csv").read_bytes() == (full_run / "results.csv").read_bytes()
    run_sweep(sweep_file, out, progress=False)
    assert len(resumed) == 1  # everything done: nothing runs

    rows = _rows(out)  # tidy: one row per member and evaluation
    assert len(rows) == 4 * 2
    assert [(r["member"], r["label"], r["n_local"], float(r["env_steps"])) for r in rows[:2]] == [
        ("s000-seed0", "four-local local_std=0.2", "4", 400.0), ("s000-seed0", "four-local local_std=0.2", "4", 800.0)]
    assert {r["seed"] for r in rows} == {"0", "1"}
    saved = json.loads((out / "configs" / "s001-seed1.json").read_text())
    assert saved["seed"] == 1 and {"n_local=2", "local_std=0.2"} <= set(saved["algo_kwargs"])
    assert Config.from_dict(saved).algo_settings.n_local == 2
    for name in ("summary.png", "curves.png", "sweep.yaml", "plan.json", "calls.jsonl"):
        assert (out / name).stat().st_size > 0, name

    other = sweep_file.with_name("other.yaml")
    other.write_text(TINY.replace("[0.2]", "[0.3]"))
    with pytest.raises(Exception, match="holds a different sweep"):
        run_sweep(other, out, progress=False)


@pytest.mark.slow
def test_two_processes_share_a_sweep_through_jax_distributed(sweep_file, full_run, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-m", "zospi_jax.run.sweep", str(sweep_file), "--out", str(out),
                               "--no-progress", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
                               "--process-id", str(i)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results[0][1][-2000:] + results[1][1][-2000:]
    calls = [json.loads(line) for line in (out / "calls.jsonl").read_text().splitlines()]
    # Each process trained its own block (here: one static group each) and wrote its members;
    # the calls are the single-process run's calls, so the table is the same to the byte.
    assert sorted((c["process"], c["members"]) for c in calls) == [
        (0, ["s000-seed0", "s000-seed1"]), (1, ["s001-seed0", "s001-seed1"])]
    assert (out / "results.csv").read_bytes() == (full_run / "results.csv").read_bytes()


def test_a_sweep_that_cannot_fit_is_refused_before_anything_compiles(tmp_path, monkeypatch):
    path = tmp_path / "huge.yaml"
    path.write_text("base: {env_kwargs: {size: 8}, batch_size: 32, buffer_size: 500000000}\nseeds: 64\n")
    monkeypatch.setattr(population, "train_group", lambda *a, **k: pytest.fail("nothing may train"))
    with pytest.raises(population.PopulationMemoryError, match=r"64 member\(s\).*GiB.*max_population"):
        run_sweep(path, tmp_path / "out", progress=False)
    assert not any((tmp_path / "out" / "members").iterdir())


@pytest.mark.parametrize("flags, message", [
    (["--coordinator", "127.0.0.1:1"], "--coordinator needs --num-processes and --process-id"),
    (["--num-processes", "2", "--process-id", "0"], "--num-processes and --process-id go with --coordinator HOST:PORT"),
    (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"],
     "--process-id must be in 0..1 and --num-processes >= 1; got --process-id 2 --num-processes 2"),
])
def test_sweep_command_refuses_incomplete_multi_host_flags(sweep_file, flags, message, capsys, tmp_path):
    from zospi_jax.run.sweep import main

    assert main([str(sweep_file), "--out", str(tmp_path / "out"), "--no-progress", *flags]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"zospi: error: {message}"]
    assert not (tmp_path / "out").exists()


def test_sweep_random_draws_and_labels(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("base: {env_kwargs: {size: 8}}\nseeds: 2\nrandom:\n  n: 3\n  seed: 1\n  fields:\n"
                    "    actor_lr: {low: 1.0e-4, high: 1.0e-2, log: true}\n    n_local: {choices: [4, 8]}\n")
    sweep = load_sweep(path)
    assert len(sweep.members) == 6 and sweep.swept_fields == ["actor_lr", "n_local"]
    lrs = [m.config.actor_lr for m in sweep.members]
    assert all(1e-4 <= lr <= 1e-2 for lr in lrs) and len(set(lrs)) == 3
    assert {m.config.algo_settings.n_local for m in sweep.members} <= {4, 8}
    assert load_sweep(path).members == sweep.members  # the draws are reproducible


def test_fig1c_script_in_its_smallest_setting(tmp_path):
    from experiments import fig1c_sampling_range as fig1c


    assert fig1c.main(["--seeds", "4", "--iterations", "5", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader((tmp_path / "fig1c_sampling_range.csv").open()))
    assert len(rows) == len(fig1c.RANGES) * 6
    assert (tmp_path / "fig1c_sampling_range.png").stat().st_size > 0
    # The figure's claim: a tiny range never leaves the start peak; ranges of 1 or more find
    # the global peak; the value never drops (the current point is a candidate).
    values = fig1c.run(seeds=32, iterations=30)
    start = float(fig1c.objective(np.float32(fig1c.START)))
    np.testing.assert_allclose(values[0, :, -1], start, atol=0.02)
    assert values[fig1c.RANGES.index(1.0), :, -1].mean() > 0.95
    assert np.all(np.diff(values, axis=2) >= -1e-6)


def test_population_benchmark_agent_steps_per_second_from_known_step_times(tmp_path, capsys, monkeypatch):
    """bench_population's arithmetic on measure_algo's figures (measure_algo itself runs for real in
    tests/test_bench_command.py): compiles of 1 s and 2 s and steps of 0.05 s and 0.1 s for
    populations 1 and 4, so 8 envs / 0.05 s = 160 agent-steps/s against 8 x 4 / 0.1 = 320, a ratio of
    2, and 800 steps / 8 envs x 0.05 s = 5 s of training against 10 s."""
    from experiments import bench_population
    from zospi_jax.run.bench import AlgoCost

    def measure(config, population, iterations):
        step = {1: 0.05, 4: 0.1}[population]
        return AlgoCost(config.algo, {1: 1.0, 4: 2.0}[population], {"step": step}, config.num_envs * population / step,
                        config.updates_per_step * population / step, population, 1000 * population, "estimate",
                        2**30, "test")

    monkeypatch.setattr(bench_population, "measure_algo", measure)
    out = tmp_path / "bench.json"
    assert bench_population.main(["--sizes", "1", "4", "--total-steps", "800", "--small", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["config"]["total_steps"] == 800 and report["config"]["num_envs"] == 8
    assert report["versions"]["jax"] and report["device"].startswith("cpu") and report["provenance"]["command"]
    got = [{k: r[k] for k in ("population", "compile_s", "run_s", "agent_steps_per_s", "ratio_to_population_1",
                              "memory_bytes")} for r in report["rows"]]
    assert got == [{"population": 1, "compile_s": 1.0, "run_s": 5.0, "agent_steps_per_s": pytest.approx(160.0),
                    "ratio_to_population_1": 1.0, "memory_bytes": 1000},
                   {"population": 4, "compile_s": 2.0, "run_s": 10.0, "agent_steps_per_s": pytest.approx(320.0),
                    "ratio_to_population_1": pytest.approx(2.0), "memory_bytes": 4000}]
    table = capsys.readouterr().out.strip().splitlines()[-2:]
    assert [line.split() for line in table] == [["1", "1.0", "5.00", "160", "1.00"], ["4", "2.0", "10.00", "320", "2.00"]]
