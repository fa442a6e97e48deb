"""Using what was trained: saved policies, eval, render, compare, TensorBoard events and log_fn."""

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.cli import main as cli
from zospi_jax.storage.policy import PolicyError, load_policy, read_policy, save_population_policies

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(total_steps=1200, eval_every=400, checkpoint_every=400, start_steps=400, env_kwargs={"size": 8}, batch_size=32,
            n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,), eval_episodes=32, updates_per_step=1,
            normalize_obs=True)


@pytest.fixture(scope="module")
def maze_run(tmp_path_factory):
    """A finished tiny maze run (observations normalised), the rows its log_fn got, and the result."""
    from zospi_jax.run.runner import train

    run_dir = tmp_path_factory.mktemp("use") / "run"
    rows = []
    result = train(Config.from_dict(TINY), run_dir=run_dir, progress=False, log_fn=rows.append)
    return run_dir, rows, result


def _csv(run_dir):
    return list(csv.DictReader((run_dir / "metrics.csv").open()))


def test_log_fn_gets_each_chunk_row_and_tensorboard_events_equal_the_csv(maze_run):
    from tbparse import SummaryReader

    from zospi_jax.storage.tb_logger import STEPS_PER_S, TAGS

    run_dir, rows, _ = maze_run
    table = _csv(run_dir)
    assert len(rows) == len(table) == 3  # once per chunk, with the chunk's row
    for got, written in zip(rows, table):
        assert set(got) == set(written)
        np.testing.assert_allclose([got[k] for k in written], [float(v) for v in written.values()], rtol=1e-6)
    reader = SummaryReader(str(run_dir))
    scalars = reader.scalars
    steps = [int(float(r["env_steps"])) for r in table]
    for column, tag in TAGS.items():
        events = scalars[scalars.tag == tag].sort_values("step")
        assert events.step.tolist() == steps, tag
        np.testing.assert_allclose(events.value, [float(r[column]) for r in table], rtol=1e-6, equal_nan=True,
                                   err_msg=tag)
    speed = scalars[scalars.tag == STEPS_PER_S].sort_values("step")
    walls = [0.0] + [float(r["wall_time"]) for r in table]
    np.testing.assert_allclose(speed.value, np.diff([0] + steps) / np.diff(walls), rtol=1e-5)
    hparams = reader.hparams
    assert dict(zip(hparams.tag, hparams.value))["algo"] == "zospi"


def test_no_tensorboard_and_a_resume_that_replaces_the_stale_events_after_its_checkpoint(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboardX import SummaryWriter

    from zospi_jax.run.runner import train

    run_dir = tmp_path / "run"
    config = Config.from_dict({**TINY, "total_steps": 800, "checkpoint_every": 0, "buffer_size": 1200})
    train(config, run_dir=run_dir, progress=False, tensorboard=False)
    assert (run_dir / "metrics.csv").is_file() and not list(run_dir.glob("events.out.*"))
    # What a run killed after its 800-step checkpoint would have left in TensorBoard.
    with SummaryWriter(str(run_dir)) as stale:
        stale.add_scalar("eval/return", 999.0, 1200)
    train(config.replace(total_steps=1200), resume_from=run_dir, progress=False)
    board = EventAccumulator(str(run_dir))  # TensorBoard's own reader, which applies the purge (tbparse does not)
    board.Reload()
    events = board.Scalars("eval/return")
    assert [e.step for e in events] == [1200]
    assert events[0].value == pytest.approx(float(_csv(run_dir)[-1]["eval_return"]), rel=1e-6)


def test_train_saves_a_policy_with_every_checkpoint_that_acts_like_the_trainer(maze_run):
    from zospi_jax.storage.policy import policy_steps
    from zospi_jax.trainer import make_trainer

    run_dir, _, result = maze_run
    assert policy_steps(run_dir) == [400, 800, 1200]
    act, config = load_policy(run_dir)
    assert config == result.config
    obs = jax.random.uniform(jax.random.PRNGKey(1), (5, 2), minval=-1, maxval=1)
    state = result.state
    expected = make_trainer(config).policy(state.actor_params, state.obs_stats, obs)
    np.testing.assert_allclose(act(obs), expected, rtol=1e-6, atol=1e-6)
    # The statistics matter: the same actor on raw observations acts differently.
    assert not np.allclose(act(obs), make_trainer(config).nets.actor.apply(state.actor_params, obs), atol=1e-4)
    early = read_policy(run_dir, step=400)
    assert early.env_steps == 400 and early.obs_stats.count < state.obs_stats.count
    with pytest.raises(PolicyError, match="no policy at step 500; saved steps: 400, 800, 1200"):
        read_policy(run_dir, step=500)


def test_population_policy_round_trip_per_member(maze_run, tmp_path):
    from zospi_jax.run.runner import versions
    from zospi_jax.trainer import make_trainer

    _, _, result = maze_run
    s = result.state
    other = jax.tree.map(lambda x: x * 0.5, s.actor_params)
    stacked = s.replace(actor_params=jax.tree.map(lambda a, b: jnp.stack([a, b]), s.actor_params, other),
                        obs_stats=jax.tree.map(lambda x: jnp.stack([x, x]), s.obs_stats))
    save_population_policies(tmp_path / "pop", stacked, result.config, versions(), seeds=[0, 1], observation_size=2,
                             action_size=2)
    obs = jnp.array([[0.3, -0.2]])
    for member, params in enumerate((s.actor_params, other)):
        saved = read_policy(tmp_path / "pop", member=member)
        for got, want in zip(jax.tree.leaves(saved.actor_params), jax.tree.leaves(params)):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(saved.obs_stats.mean, s.obs_stats.mean)
        act, _ = load_policy(tmp_path / "pop", member=member)
        np.testing.assert_allclose(act(obs), make_trainer(result.config).policy(params, s.obs_stats, obs), rtol=1e-6)
    with pytest.raises(PolicyError, match="population of 2 members: pick one with member=0..1"):
        load_policy(tmp_path / "pop")
    with pytest.raises(PolicyError, match="member 2 is out of range"):
        load_policy(tmp_path / "pop", member=2)


def test_older_layouts_load_or_say_why_not(maze_run, tmp_path):
    import orbax.checkpoint as ocp

    run_dir, _, result = maze_run
    s = result.state
    # The runner's former params/ layout: actor, critics and targets, no observation statistics.
    old = tmp_path / "old"
    old.mkdir()
    shutil.copy(run_dir / "config.json", old / "config.json")
    ocp.PyTreeCheckpointer().save((old / "params").resolve(), jax.device_get(
        {"actor": s.actor_params, "actor_target": s.actor_target, "critic": s.critic_params,
         "critic_target": s.critic_target}))
    with pytest.raises(PolicyError, match="holds no observation statistics, but the run was trained with "
                                          "normalize_obs=True"):
        load_policy(old)
    # With its full-state checkpoints the statistics are there.
    shutil.copytree(run_dir / "checkpoints", old / "checkpoints")
    saved = read_policy(old)
    assert saved.layout == "checkpoint" and saved.env_steps == 1200
    np.testing.assert_array_equal(saved.obs_stats.m2, s.obs_stats.m2)
    # Without normalisation params/ alone is enough.
    shutil.rmtree(old / "checkpoints")
    saved_config = json.loads((old / "config.json").read_text())
    saved_config["config"]["normalize_obs"] = False
    (old / "config.json").write_text(json.dumps(saved_config))
    act, config = load_policy(old)
    obs = jnp.array([[0.5, 0.5]])
    from zospi_jax.core.networks import Actor

    np.testing.assert_allclose(act(obs), Actor((16,), 2).apply(s.actor_params, obs), rtol=1e-6)
    # experiments/locomotion.py's former layout: orbax arrays stacked over seeds, the run file beside them.
    runs = tmp_path / "runs"
    runs.mkdir()
    stacked = jax.tree.map(lambda x: np.stack([x, x]), jax.device_get({"actor": s.actor_params,
                                                                       "obs_stats": s.obs_stats}))
    with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
        checkpointer.save((runs / "four_solution_maze-zospi-policy").resolve(), args=ocp.args.StandardSave(stacked))
    (runs / "four_solution_maze-zospi.json").write_text(json.dumps(
        {"config": result.config.to_dict(), "steps": [1200], "returns": [[1.0], [2.0]]}))
    saved = read_policy(runs / "four_solution_maze-zospi-policy", member=1)
    assert saved.layout == "locomotion" and saved.env_steps == 1200
    np.testing.assert_array_equal(saved.obs_stats.mean, s.obs_stats.mean)
    (runs / "four_solution_maze-zospi.json").unlink()
    with pytest.raises(PolicyError, match="its run file .* is missing"):
        read_policy(runs / "four_solution_maze-zospi-policy")
    # The project's own locomotion data: five ant seeds of 27 observations and 8 actions.
    ant = read_policy(ROOT / "docs/data/locomotion-40envs/runs/ant-zospi-policy")
    assert (ant.members, ant.observation_size, ant.action_size, ant.config.env) == (5, 27, 8, "ant")
    with pytest.raises(PolicyError, match="holds no saved policy"):
        load_policy(tmp_path)


def test_zospi_eval_reproduces_the_runs_final_evaluation(maze_run, capsys):
    run_dir, _, result = maze_run
    assert cli(["eval", str(run_dir), "--episodes", "256", "--seed", "7"]) == 0
    assert "four_solution_maze: return" in capsys.readouterr().out
    r = json.loads((run_dir / "eval.json").read_text())
    assert r["episodes"] == len(r["returns"]) == 256 and r["env_steps"] == 1200
    assert r["length_mean"] == 16  # the maze never ends early: 2 x size steps
    final, final_std = result.metrics["eval_return"][-1], result.metrics["eval_return_std"][-1]
    # Two independent estimates of the same mean return: within 4 standard errors of their difference.
    noise = math.sqrt(final_std**2 / TINY["eval_episodes"] + r["return_std"] ** 2 / 256)
    assert abs(r["return_mean"] - final) <= 4 * noise + 1e-3, (r["return_mean"], final, noise)
    assert cli(["eval", str(run_dir), "--env", "probe_two_peak"]) == 2
    assert "observations of size 1 and actions of size 1, but the policy" in capsys.readouterr().err
    assert cli(["eval", str(run_dir), "--checkpoint", "12"]) == 2
    assert "no policy at step 12" in capsys.readouterr().err


def _not_blank(frame):
    return frame.dtype == np.uint8 and frame.std() > 5 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 10


def test_render_maze_draws_trajectories_to_mp4_and_gif(maze_run, tmp_path):
    import imageio.v3 as iio

    from zospi_jax.analysis.render import render_frames, write_video

    run_dir, _, _ = maze_run
    frames, fps = render_frames(run_dir, episodes=9, steps=4, width=96, height=80)
    assert len(frames) == 5 and all(f.shape == (80, 96, 3) for f in frames)
    assert all(_not_blank(f) for f in frames) and not np.array_equal(frames[0], frames[-1])  # the paths grow
    gif = write_video(frames, tmp_path / "maze.gif", fps)
    assert gif.suffix == ".gif" and iio.imread(gif).shape[:3] == (5, 80, 96)
    assert cli(["render", str(run_dir), "--out", str(tmp_path / "maze.mp4"), "--episodes", "4", "--steps", "3",
                "--width", "64", "--height", "48"]) == 0
    assert (tmp_path / "maze.mp4").stat().st_size > 0


@pytest.mark.slow
def test_render_hopper_with_mujoco(tmp_path):
    from zospi_jax.core.networks import Actor
    from zospi_jax.core.normalization import init_stats
    from zospi_jax.storage.policy import save_policy
    from zospi_jax.analysis.render import render_frames

    config = Config(env="hopper", actor_hidden=(8,), critic_hidden=(8,), num_envs=2, eval_every=16, total_steps=32, buffer_size=64, batch_size=8, start_steps=8, algo_kwargs=dict(n_local=2, n_global=2))
    params = Actor((8,), 3).init(jax.random.PRNGKey(0), jnp.zeros(11))  # untrained: any policy draws
    save_policy(tmp_path / "policies" / "0", params, init_stats(11), config, {}, env_steps=0, observation_size=11,
                action_size=3)
    frames, fps = render_frames(tmp_path, steps=8, width=64, height=48)
    # Every 4th of the 0.008 s physics steps (about 30 frames/s): steps 0 and 4, then the last one.
    assert len(frames) == 3 and fps == pytest.approx(31.25)
    assert all(f.shape == (48, 64, 3) and _not_blank(f) for f in frames)


def test_render_without_gl_says_what_to_install():
    code = ("import mujoco\nfrom zospi_jax.analysis.render import RenderError, open_renderer\n"
            "model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\".1\"/></worldbody></mujoco>')\n"
            "try:\n    open_renderer(model, 32, 32)\nexcept RenderError as err:\n    print(err)\n")
    env = dict(os.environ, MUJOCO_GL="osmesa")  # a backend whose library is not installed here
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    lines = [line for line in done.stdout.splitlines() if "OpenGL" in line]  # brax may print import notes
    assert len(lines) == 1 and lines[0].endswith("apt-get install libegl1 libgl1-mesa-dri libegl-mesa0"), done


def _fake_run(path, returns, **fields):
    path.mkdir(parents=True)
    config = Config.from_dict(fields).to_dict()
    (path / "config.json").write_text(json.dumps({"config": config, "versions": {}, "resumes": []}))
    with (path / "metrics.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_steps", "eval_return", "eval_return_std"])
        for i, value in enumerate(returns):
            writer.writerow([4000 * (i + 1), value, 0.0])


def test_compare_groups_seeds_and_writes_figure_and_table(tmp_path, capsys):
    _fake_run(tmp_path / "z0", [1.0, 5.0, 3.0], algo="zospi", seed=0)
    _fake_run(tmp_path / "z1", [2.0, 4.0, 7.0], algo="zospi", seed=1)
    _fake_run(tmp_path / "t0", [0.0, 6.0, 2.0], algo="td3", seed=0)
    sweep = tmp_path / "sweep"
    (sweep / "members").mkdir(parents=True)
    (sweep / "configs").mkdir()
    (sweep / "plan.json").write_text(json.dumps([{"id": "m0", "label": "tau=0.01 seed=0", "seed": 0, "swept": {}},
                                                 {"id": "m1", "label": "tau=0.01 seed=1", "seed": 1, "swept": {}}]))
    (sweep / "configs" / "m0.json").write_text(json.dumps(Config(algo="td3", tau=0.01).to_dict()))
    (sweep / "members" / "m0.csv").write_text("env_steps,eval_return\n4000,1.0\n8000,9.0\n")  # m1: not trained yet
    out = tmp_path / "figs" / "cmp.png"
    assert cli(["compare", str(tmp_path / "z0"), str(tmp_path / "z1"), str(tmp_path / "t0"), str(sweep),
                "--out", str(out)]) == 0
    assert out.stat().st_size > 0
    table = (tmp_path / "figs" / "cmp.md").read_text()
    assert table in capsys.readouterr().out
    assert "| algo=zospi, tau=0.005 | 2 | 12000 | 5.00 +- 2.00 | 6.00 +- 1.00 |" in table
    assert "| algo=td3, tau=0.005 | 1 | 12000 | 2.00 | 6.00 |" in table
    assert "| algo=td3, tau=0.01 | 1 | 8000 | 9.00 | 9.00 |" in table
    assert cli(["compare", str(tmp_path / "figs")]) == 2
    assert "neither a run folder" in capsys.readouterr().err


def test_the_committed_compare_table_rebuilds_from_its_runs(tmp_path):
    from zospi_jax.analysis.compare import compare

    runs = sorted((ROOT / "docs/data/maze-compare/runs").iterdir())
    _, _, text = compare(runs, tmp_path / "compare.png")
    assert text == (ROOT / "docs/figures/maze-compare/compare.md").read_text()
    assert text in (ROOT / "README.md").read_text()
