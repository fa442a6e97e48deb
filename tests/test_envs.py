"""The trainer's env loop: time limits are truncation, and the replay keeps the TRUE final obs."""

import jax
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.training import make_trainer


def _collect(config: Config):
    """One chunk of random-action steps; returns the replay's transitions in insertion order."""
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = trainer.init(jax.random.PRNGKey(0), hp)
    state, _ = jax.jit(trainer.train_chunk)(state, hp)
    exp = jax.device_get(state.replay.experience)
    steps = config.iterations_per_chunk
    # flashbax stores [1, capacity, ...]: insertion t holds envs t*E .. t*E+E-1.
    take = lambda x: x[0, : steps * config.num_envs].reshape(steps, config.num_envs, *x.shape[2:])
    return jax.tree.map(take, exp), state


def test_maze_truncation_keeps_true_final_observation():
    config = Config(maze_size=4, num_envs=2, eval_every=20, total_steps=20, start_steps=10_000, batch_size=4,
                    eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), n_local=1, n_global=1)
    tr, _ = _collect(config)  # episodes of 8 steps: truncation after steps 7 and 15
    assert np.all(tr.terminated == 0.0)
    for t in range(9):
        same = np.allclose(tr.next_obs[t], tr.obs[t + 1])
        assert same == (t != 7), t  # within an episode next_obs[t] is obs[t+1]; at the cut it is not
    # The stored final observation is one legal move from the last one (a unit step = 2/N in obs).
    assert np.all(np.abs(tr.next_obs[7] - tr.obs[7]) <= 2 / 4 + 1e-6)


def test_finished_envs_restart_from_the_reset_pool_which_is_redrawn_every_reset_refresh_steps():
    config = Config(maze_size=4, num_envs=3, eval_every=24, total_steps=24, start_steps=10_000, batch_size=4,
                    eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), n_local=1, n_global=1, reset_refresh=5)
    trainer, hp = make_trainer(config), config.hyperparams()
    state = trainer.init(jax.random.PRNGKey(0), hp)
    step = jax.jit(lambda s: trainer.iterate(s, hp, 1)[0])
    finished_any = 0
    for t in range(16):  # maze episodes last 8 steps: every env finishes at t = 7 and t = 15 (or sooner)
        before, state = state, step(state)
        done = np.asarray(state.env_state.info["steps"]) == 0  # the episode counter restarts on a reset
        pool_obs, obs = np.asarray(before.reset_pool.obs), np.asarray(state.env_state.obs)
        np.testing.assert_array_equal(obs[done], pool_obs[done])
        assert not np.any(np.all(obs[~done] == pool_obs[~done], axis=-1))
        finished_any += done.sum()
        redrawn = not np.array_equal(np.asarray(state.reset_pool.obs), pool_obs)
        assert redrawn == ((t + 1) % 5 == 0), t
    assert finished_any >= 6


@pytest.mark.slow
@pytest.mark.parametrize("env", ["halfcheetah"])
def test_brax_task_steps_inside_the_scan_and_bootstraps_through_the_time_limit(env):
    config = Config(env=env, num_envs=2, eval_every=8, total_steps=8, episode_length=3, start_steps=10_000,
                    batch_size=4, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2,
                    backend="positional" if env == "halfcheetah" else "mjx")
    tr, state = _collect(config)
    assert tr.obs.shape[-1] == make_trainer(config).env_info.env.observation_size
    assert np.all(np.isfinite(tr.next_obs))
    # halfcheetah never terminates: the cut at step 3 is truncation, stored with terminated=0
    # and a final obs that is not the reset obs of the next episode.
    if env == "halfcheetah":
        assert np.all(tr.terminated == 0.0)
        assert not np.allclose(tr.next_obs[2], tr.obs[3])
        np.testing.assert_allclose(tr.next_obs[1], tr.obs[2])
    assert int(state.env_steps) == 8


def test_running_observation_statistics_match_numpy():
    from zospi_jax.normalization import init_stats, normalize, update_stats

    data = np.random.default_rng(0).normal(3.0, 2.0, size=(5, 7, 3)).astype(np.float32)
    stats = init_stats(3)
    np.testing.assert_array_equal(normalize(stats, data[0]), data[0])  # identity before any data
    for chunk in data:
        stats = update_stats(stats, chunk)
    flat = data.reshape(-1, 3)
    np.testing.assert_allclose(stats.mean, flat.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats.m2 / stats.count, flat.var(0), rtol=1e-4)
    np.testing.assert_allclose(normalize(stats, flat).std(0), 1.0, rtol=1e-3)


def test_normalize_obs_run_tracks_every_observation():
    config = Config(maze_size=8, total_steps=800, eval_every=400, start_steps=400, eval_episodes=4,
                    batch_size=32, n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,),
                    updates_per_step=1, normalize_obs=True)
    from zospi_jax import train

    result = train(config, progress=False)
    assert float(result.state.obs_stats.count) == 800
    # Maze positions are uniform-ish over [-1, 1]^2: std well away from 1 and mean near 0.
    std = np.sqrt(np.asarray(result.state.obs_stats.m2) / 800)
    assert np.all(std > 0.2) and np.all(std < 0.9)
    assert np.isfinite(result.metrics["eval_return"]).all()
