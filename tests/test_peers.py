"""The peer baselines (experiments/peers.py) through experiments/locomotion.py's command line.

rejax's TD3 and brax's SAC run end to end here on a 2x2 maze standing in for hopper (the task
name, files and table are hopper's): tracing rejax's TD3 on MJX hopper alone takes over two
minutes on this 2-core CPU and compiling it about five, so the MJX task itself is left to the
GPU runs; the env plumbing (brax's wrappers, rejax's brax adapter, brax's SAC wrappers) is the
same for both envs, which are both brax ``Env`` classes.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import zospi_jax.envs as envs
from experiments import locomotion, peers


@pytest.fixture
def maze_for_hopper(monkeypatch):
    monkeypatch.setattr(peers, "make_env", lambda task, backend, episode_length: envs.make_env(
        "four_solution_maze", env_kwargs={"size": 2}, episode_length=episode_length))


def _main(out, algo, *extra):
    return locomotion.main(["--out", str(out), "--tasks", "hopper", "--algos", algo, "--steps", "32", "--eval-every",
                            "16", "--seeds", "2", "--smoke", *extra])


def _run_file(out, algo):
    return json.loads((out / "runs" / f"hopper-{algo}.json").read_text())


def test_rejax_td3_runs_stops_and_resumes_exactly_through_the_script(tmp_path, maze_for_hopper):
    assert _main(tmp_path / "straight", "td3-rejax") == 0
    straight = _run_file(tmp_path / "straight", "td3-rejax")
    assert straight["complete"] and straight["steps"] == [16, 32] and np.asarray(straight["returns"]).shape == (2, 2)
    assert straight["settings"]["num_envs"] == 2 and straight["versions"]["device"]
    table = (tmp_path / "straight" / "table.md").read_text()
    assert "| hopper | TD3 (rejax) | 32 | 2 |" in table and "| hopper | ZOSPI (ours) | | | not run |" in table
    assert "treats truncation as termination" in table
    assert "hopper,td3-rejax,1,32," in (tmp_path / "straight" / "returns.csv").read_text()

    broken = tmp_path / "broken"
    assert _main(broken, "td3-rejax", "--checkpoint", "--max-chunks", "1") == 0
    assert _run_file(broken, "td3-rejax")["steps"] == [16]
    assert "(partial: 16 steps)" in (broken / "table.md").read_text()
    assert (broken / "runs" / "hopper-td3-rejax-state").is_dir()
    assert _main(broken, "td3-rejax", "--resume") == 0
    resumed = _run_file(broken, "td3-rejax")
    assert resumed["returns"] == straight["returns"] and resumed["resumes"][0]["at_env_steps"] == 16
    assert not (broken / "runs" / "hopper-td3-rejax-state").exists()


def test_sac_brax_runs_seed_by_seed_and_resumes_with_the_next_seed(tmp_path, maze_for_hopper):
    assert _main(tmp_path, "sac-brax", "--max-chunks", "1") == 0
    first = _run_file(tmp_path, "sac-brax")
    assert not first["complete"] and len(first["returns"]) == 1
    # brax evaluates after its 16-step prefill plus each of 2 equal epochs: 24 and 32.
    assert first["steps"] == [24, 32]
    assert "| hopper | SAC (brax) | 32 | 1 | " in (tmp_path / "table.md").read_text()
    assert "(partial: 1 of 2 seeds)" in (tmp_path / "table.md").read_text()
    assert _main(tmp_path, "sac-brax", "--resume") == 0
    done = _run_file(tmp_path, "sac-brax")
    assert done["complete"] and len(done["returns"]) == 2 and done["returns"][0] == first["returns"][0]
    assert done["resumes"][0]["at_seed"] == 1 and len(done["seed_s"]) == 2
    assert "| hopper | SAC (brax) | 32 | 2 | " in (tmp_path / "table.md").read_text()
    done["complete"] = False  # a run file of other settings is not mixed into: it stops, and stays as it was
    (tmp_path / "runs" / "hopper-sac-brax.json").write_text(json.dumps(done))
    with pytest.raises(SystemExit):
        locomotion.main(["--out", str(tmp_path), "--tasks", "hopper", "--algos", "sac-brax", "--steps", "64",
                         "--eval-every", "16", "--seeds", "2", "--smoke", "--resume"])
    assert _run_file(tmp_path, "sac-brax") == done


def test_rejax_td3_is_matched_to_one_update_per_interaction(maze_for_hopper):
    args = locomotion.Args(out=Path("unused"), steps=300_000, seeds=10)
    settings = peers.settings_for("hopper", "td3-rejax", args)
    algo = peers._rejax_td3(settings)
    assert (algo.num_envs, algo.num_epochs, algo.policy_delay) == (40, 40, 2)
    assert (algo.batch_size, algo.fill_buffer, algo.buffer_size) == (256, 10_000, 300_000)
    assert algo.learning_rate == 3e-4 and algo.exploration_noise == 0.1 and not algo.normalize_observations
    # One target average per 40 actor updates moves the targets as far as 40 averages with tau 0.005.
    np.testing.assert_allclose(algo.polyak, 0.995 ** 40)
    assert (algo.eval_freq, algo.total_timesteps) == (30_000, 30_000)  # one chunk per evaluation interval
    assert algo.actor.hidden_layer_sizes == (256, 256) and algo.critic.hidden_layer_sizes == (256, 256)


@pytest.mark.parametrize("algo, num_envs, field", [("td3-rejax", "32", "num_envs x policy_delay (64)"),
                                                    ("sac-brax", "48", "prefill (10032 steps)")])
def test_settings_a_peer_cannot_run_stop_before_anything_is_written(tmp_path, algo, num_envs, field, capsys):
    with pytest.raises(SystemExit):
        locomotion.main(["--out", str(tmp_path / "out"), "--tasks", "hopper", "--algos", algo, "--num-envs", num_envs])
    assert field in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_peer_that_cannot_import_is_a_table_row_that_says_why(tmp_path, monkeypatch):
    def missing(settings):
        raise ModuleNotFoundError("No module named 'gymnax'")

    monkeypatch.setattr(peers, "_rejax_td3", missing)
    assert _main(tmp_path, "td3-rejax") == 0
    assert _run_file(tmp_path, "td3-rejax")["not_run"] == "ModuleNotFoundError: No module named 'gymnax'"
    assert ("| hopper | TD3 (rejax) | | | not run (ModuleNotFoundError: No module named 'gymnax') |"
            in (tmp_path / "table.md").read_text())
