"""Brax/MJX tasks on the CPU, a few steps each (the real runs want a GPU: docs/results/locomotion.md).

Compiling MJX's step for one task costs 40-100 s on this 2-core CPU (humanoid 100 s), so each task's
batched reset and steps are traced here (``jax.eval_shape``), and the MJX backend (the default) is
run end to end on hopper by the locomotion script's test.
"""

import argparse
import json
import subprocess
import sys
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.envs import BRAX_ENVS, make_env

ROOT = Path(__file__).resolve().parents[1]


def _script_args(**overrides) -> argparse.Namespace:
    """experiments/locomotion.py's arguments as ``config_for`` reads them: the 300k defaults."""
    return argparse.Namespace(**{**dict(steps=300_000, eval_every=0, smoke=False, num_envs=0), **overrides})


@pytest.mark.slow
@pytest.mark.parametrize("name", BRAX_ENVS)
def test_every_brax_task_traces_a_batched_reset_and_steps_at_the_default_backend(name):
    # Traced, not compiled (jax.eval_shape): the shapes and dtypes every task's batched reset and
    # steps give at MJX, the backend users get. Running them is tested on halfcheetah with the
    # positional pipeline inside the trainer's scan (tests/test_envs.py) and on MJX hopper by the
    # locomotion script's test below; compiling and running all five took 72 s of the suite.
    info = make_env(name)
    env = info.env
    assert info.raw.backend == "mjx"

    def reset_and_step(keys):
        step = lambda _, s: jax.vmap(env.step)(s, jnp.zeros((2, env.action_size)))  # noqa: E731
        return jax.lax.fori_loop(0, 2, step, jax.vmap(env.reset)(keys))

    states = jax.eval_shape(reset_and_step, jax.random.split(jax.random.PRNGKey(0), 2))
    assert states.obs.shape == (2, info.observation_size) and states.obs.dtype == jnp.float32
    assert states.reward.shape == states.done.shape == (2,)
    assert states.info["steps"].shape == (2,) and "truncation" in states.info
    assert info.episode_length == 1000


@pytest.mark.slow
def test_locomotion_script_smallest_setting(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "experiments.locomotion", "--out", str(tmp_path),
                           "--tasks", "hopper", "--algos", "zospi", "--steps", "32", "--eval-every", "16", "--seeds",
                           "2", "--smoke", "--reward-terms"],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads((tmp_path / "runs" / "hopper-zospi.json").read_text())
    # The final policies taken apart: brax hopper's reward is forward + healthy + ctrl (ctrl <= 0).
    terms = {k: np.asarray(v) for k, v in run["final_terms"].items()}
    assert set(terms) == {"return", "length", "reward_forward", "reward_healthy", "reward_ctrl", "x_distance"}
    assert all(v.shape == (2,) for v in terms.values())
    np.testing.assert_allclose(terms["return"], terms["reward_forward"] + terms["reward_healthy"] + terms["reward_ctrl"],
                               rtol=1e-4, atol=1e-4)
    assert np.all((terms["length"] >= 1) & (terms["length"] <= 8)) and np.all(terms["reward_ctrl"] <= 0)
    assert "final   reward_healthy per seed" in proc.stdout
    # Forward reward is weight 1 x velocity, so its sum times dt is the distance (up to the reset noise).
    from zospi_jax.envs import make_env

    np.testing.assert_allclose(terms["reward_forward"] * make_env("hopper").raw.dt, terms["x_distance"], atol=0.02)
    assert np.asarray(run["returns"]).shape == (2, 2) and run["steps"] == [16, 32]
    assert run["config"]["backend"] == "mjx"
    assert run["versions"]["jax"] == jax.__version__ and run["versions"]["device"]
    assert "| hopper | ZOSPI (ours) | 32 | 2 |" in (tmp_path / "table.md").read_text()
    assert "not run" in (tmp_path / "table.md").read_text()  # TD3 was not asked for
    assert (tmp_path / "curves-hopper.png").stat().st_size > 0
    # The final policies were saved: the same terms come back from them in a later call (on any machine).
    assert (tmp_path / "runs" / "hopper-zospi" / "policies" / "32").is_dir()
    del run["final_terms"]
    (tmp_path / "runs" / "hopper-zospi.json").write_text(json.dumps(run))
    again = subprocess.run([sys.executable, "-m", "experiments.locomotion", "--out", str(tmp_path),
                            "--terms-from-policies"], capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert again.returncode == 0, again.stderr[-3000:]
    rerun = json.loads((tmp_path / "runs" / "hopper-zospi.json").read_text())
    for name, values in terms.items():
        np.testing.assert_allclose(rerun["final_terms"][name], values, rtol=1e-5, atol=1e-5, err_msg=name)
    assert rerun["final_terms_versions"]["jax"] == jax.__version__
    assert rerun["returns"] == run["returns"] and "| hopper | ZOSPI (ours) | 32 | 2 |" in again.stdout


def test_table_marks_a_run_cut_short_and_plots_it_beside_a_finished_one(tmp_path):
    from experiments import locomotion

    (tmp_path / "runs").mkdir()
    finished = dict(task="walker2d", algo="td3", steps=[10, 20, 30], returns=[[1.0, 2.0, 3.0], [1.0, 2.0, 5.0]],
                    complete=True)
    cut_short = dict(task="walker2d", algo="zospi", steps=[10, 20], returns=[[1.0, 6.0], [1.0, 8.0]], complete=False)
    for run in (finished, cut_short):
        (tmp_path / "runs" / f"walker2d-{run['algo']}.json").write_text(json.dumps(run))
    table = locomotion.report(tmp_path)
    assert "| walker2d | ZOSPI (ours) | 20 | 2 | 7 +- 1 (partial: 20 steps) | 4 +- 0 | (partial) | 3776 |" in table
    assert "| walker2d | TD3 (ours) | 30 | 2 | 4 +- 1 | 2 +- 0 | 4 [3, 5] | 1679 |" in table
    assert (tmp_path / "curves-walker2d.png").stat().st_size > 0
    assert "walker2d,zospi,1,20,8.000" in (tmp_path / "returns.csv").read_text()


def test_report_only_keeps_the_training_machines_versions_record(tmp_path):
    from experiments import locomotion

    (tmp_path / "runs").mkdir()
    run = dict(task="hopper", algo="td3", steps=[10], returns=[[1.0], [3.0]], complete=True)
    (tmp_path / "runs" / "hopper-td3.json").write_text(json.dumps(run))
    record = '{"versions": {"device": "NVIDIA H200"}}'
    (tmp_path / "versions.json").write_text(record)
    assert locomotion.main(["--out", str(tmp_path), "--report-only"]) == 0
    assert (tmp_path / "versions.json").read_text() == record
    assert "| hopper | ZOSPI (ours) | | | not run |" in (tmp_path / "table.md").read_text()
    assert "| hopper | TD3 (ours) | 10 | 2 | 2 +- 1 |" in (tmp_path / "table.md").read_text()


def test_num_envs_keeps_one_update_per_interaction():
    from experiments import locomotion

    default = locomotion.config_for("hopper", "zospi", _script_args())
    assert (default.num_envs, default.updates_per_step) == (40, 40)
    wide = locomotion.config_for("hopper", "td3", _script_args(num_envs=32))
    assert (wide.num_envs, wide.updates_per_step, wide.batch_size) == (32, 32, default.batch_size)
    with pytest.raises(SystemExit):  # 30,000-step evaluation interval is not a multiple of 32 envs
        locomotion.main(["--out", "/tmp/unused-loco", "--tasks", "hopper", "--num-envs", "32"])


def test_report_builds_the_table_and_the_tidy_csv_from_run_files(tmp_path):
    """``report`` on hand-made run files: final return mean +- population std over seeds, a run cut
    short marked with where it stopped, a missing algorithm "not run", the paper's columns, tasks
    in the script's order, and one CSV row per (seed, evaluation)."""
    from experiments import locomotion

    runs = tmp_path / "runs"
    runs.mkdir()

    def write(task, algo, steps, returns, complete=True, device=None, precision="default"):
        record = dict(task=task, algo=algo, steps=steps, returns=returns, complete=complete)
        if device:
            record.update(versions={"device": device}, config={"matmul_precision": precision})
        (runs / f"{task}-{algo}.json").write_text(json.dumps(record))

    # Finals 100, 200, 300: mean 200, population std sqrt(20000 / 3) = 81.65.
    write("walker2d", "zospi", [10, 20], [[5.0, 100.0], [6.0, 200.0], [7.0, 300.0]])
    # Finals 1000, 1010: mean 1005, std 5; stopped at 10 of 20 steps.
    write("walker2d", "td3", [10], [[1000.0], [1010.0]], complete=False)
    # Finals -3.4, -1.4: mean -2.4, std 1.0.
    write("hopper", "td3", [10, 20], [[0.0, -3.4], [0.0, -1.4]], device="cpu")
    # A pair from two devices is no pair; one from the same card and precision is.
    write("halfcheetah", "zospi", [10], [[1.0], [2.0]], device="NVIDIA H200")
    write("halfcheetah", "td3", [10], [[0.0], [3.0]], device="cpu")
    write("ant", "zospi", [10], [[1.0], [2.0]], device="NVIDIA H200", precision="highest")
    write("ant", "td3", [10], [[0.0], [3.0]], device="NVIDIA H200", precision="highest")

    table = locomotion.report(tmp_path)
    h_zospi, h_td3 = locomotion.PAPER["hopper"]
    w_zospi, w_td3 = locomotion.PAPER["walker2d"]
    lines = table.splitlines()
    # Last-3 means per seed: walker2d ZOSPI (5+100)/2, (6+200)/2, (7+300)/2 = 52.5, 103, 153.5:
    # mean 103, std 41. The IQM of three finals is the middle one.
    assert lines[2:4] == [f"| hopper | ZOSPI (ours) | | | not run | | | {h_zospi} | |",
                          f"| hopper | TD3 (ours) | 20 | 2 | -2 +- 1 | -1 +- 0 | -2 [-3, -1] | {h_td3} | cpu, float32 |"]
    walker = [line for line in lines if line.startswith(("| walker2d | ZOSPI (ours)", "| walker2d | TD3 (ours)"))]
    assert walker == [f"| walker2d | ZOSPI (ours) | 20 | 3 | 200 +- 82 | 103 +- 41 | 200 [100, 300] | {w_zospi} | "
                      "unknown |",
                      f"| walker2d | TD3 (ours) | 10 | 2 | 1005 +- 5 (partial: 10 steps) | 1005 +- 5 | (partial) "
                      f"| {w_td3} | unknown |"]
    assert "| walker2d | not run | not run |" in lines  # its TD3 did not finish
    assert ("| halfcheetah | no same-device pair (NVIDIA H200, default vs cpu, float32) | not run |" in lines)
    # ant: finals 1, 2 against 0, 3: each ZOSPI seed beats one of two TD3 seeds, P = 0.5.
    assert any(line.startswith("| ant | 0.50 [") for line in lines)
    assert any(line.startswith("| ant | TD3 (ours) |") and line.endswith("| NVIDIA H200, highest |") for line in lines)
    assert (tmp_path / "table.md").read_text() == table
    rows = (tmp_path / "returns.csv").read_text().splitlines()
    assert rows[0] == "task,algo,seed,env_steps,eval_return"
    assert len(rows) == 1 + 4 + 1 * 2 + 2 * 3 + 4 * 2  # hopper-td3, walker2d-td3, walker2d-zospi, halfcheetah, ant
    assert "walker2d,zospi,2,20,300.000" in rows and "walker2d,td3,1,10,1010.000" in rows


def test_a_run_stopped_between_chunks_resumes_exactly(tmp_path, monkeypatch, capsys):
    """--checkpoint / --max-chunks / --resume through the run driver, with a tiny maze standing in
    for the brax task (the loop, the saved state and the run file are what is tested)."""
    from experiments import locomotion
    from zospi_jax import Config
    from zospi_jax.run import driver

    def tiny(task, algo, args):
        return Config(env="four_solution_maze", algo=algo, env_kwargs={"size": 2}, num_envs=3, total_steps=args.steps,
                      eval_every=args.eval_every, buffer_size=256, start_steps=6, batch_size=4, updates_per_step=1,
                      eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,))

    monkeypatch.setattr(locomotion, "config_for", tiny)
    # A clock that ticks once per reading, and 1000 times while a checkpoint is saved or restored:
    # run_s must count the chunks alone (one tick each), however long the checkpoints take.
    ticks = iter(range(10**9))
    clock = types.SimpleNamespace(now=0)
    monkeypatch.setattr(driver, "time", types.SimpleNamespace(perf_counter=lambda: clock.now + next(ticks)))

    def slow(method):
        def wrapped(*args, **kwargs):
            clock.now += 1000
            return method(*args, **kwargs)
        return wrapped

    monkeypatch.setattr(locomotion.checkpointing, "load", slow(locomotion.checkpointing.load))
    monkeypatch.setattr(locomotion.checkpointing.Checkpointer, "save", slow(locomotion.checkpointing.Checkpointer.save))

    def call(out, *extra):
        return locomotion.main(["--out", str(out), "--tasks", "hopper", "--algos", "td3", "--steps", "48",
                                "--eval-every", "12", "--seeds", "2", *extra])

    def run_file(out):
        return json.loads((out / "runs" / "hopper-td3.json").read_text())

    assert call(tmp_path / "straight") == 0
    straight = run_file(tmp_path / "straight")
    assert straight["complete"] and straight["steps"] == [12, 24, 36, 48] and "resumes" not in straight

    broken, state_dir = tmp_path / "broken", tmp_path / "broken" / "runs" / "hopper-td3"
    assert call(broken, "--checkpoint", "--max-chunks", "1") == 0  # a call stopped after one chunk
    first = run_file(broken)
    assert not first["complete"] and first["steps"] == [12]
    assert first["returns"] == [curve[:1] for curve in straight["returns"]]
    assert (state_dir / "checkpoints" / "12").is_dir() and (state_dir / "policies" / "12").is_dir()
    assert call(broken, "--resume", "--max-chunks", "2") == 0
    assert run_file(broken)["steps"] == [12, 24, 36] and (state_dir / "checkpoints" / "36").is_dir()
    assert not (state_dir / "checkpoints" / "12").exists()  # one kept
    assert call(broken, "--resume") == 0
    resumed = run_file(broken)
    # The same run as the unbroken one, every evaluation bit for bit (the same keys and chunks).
    assert resumed["complete"] and resumed["steps"] == straight["steps"] and resumed["returns"] == straight["returns"]
    assert [r["at_env_steps"] for r in resumed["resumes"]] == [12, 36]
    assert resumed["versions"] == straight["versions"]
    assert first["run_s"] == 1 and resumed["run_s"] == straight["run_s"] == 4  # one tick per chunk
    assert not (state_dir / "checkpoints").exists() and (state_dir / "policies" / "48").is_dir()
    capsys.readouterr()
    assert call(broken, "--resume") == 0  # finished: skipped, its file untouched
    assert "finished before, skipped" in capsys.readouterr().out and run_file(broken) == resumed

    other = tmp_path / "other"
    assert call(other, "--checkpoint", "--max-chunks", "1") == 0
    with pytest.raises(SystemExit) as stopped:  # other settings: refused, the saved state left as it was
        locomotion.main(["--out", str(other), "--tasks", "hopper", "--algos", "td3", "--steps", "48",
                         "--eval-every", "24", "--seeds", "2", "--resume"])
    assert stopped.value.code == 2 and "cannot resume" in capsys.readouterr().err
    assert (other / "runs" / "hopper-td3" / "checkpoints" / "12").is_dir()
