"""The trainer's env loop: time limits are truncation, and the replay keeps the TRUE final obs."""

import jax
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.trainer import make_trainer


def _collect(config: Config):
    """One chunk's training iterations with random actions (``iterate``: the chunk's scan, without
    the evaluation that ends a chunk); returns the replay's transitions in insertion order."""
    trainer = make_trainer(config)
    hp = config.hyperparams()
    steps = config.iterations_per_chunk
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    state, _ = jax.jit(lambda s, h: trainer.iterate(s, h, steps))(state, hp)
    exp = jax.device_get(state.replay.experience)
    # flashbax stores [1, capacity, ...]: insertion t holds envs t*E .. t*E+E-1.
    take = lambda x: x[0, : steps * config.num_envs].reshape(steps, config.num_envs, *x.shape[2:])
    return jax.tree.map(take, exp), state


def test_maze_truncation_keeps_true_final_observation():
    config = Config(env_kwargs={"size": 4}, num_envs=2, eval_every=20, total_steps=20, start_steps=10_000, batch_size=4, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), algo_kwargs=dict(n_local=1, n_global=1))
    tr, _ = _collect(config)  # episodes of 8 steps: truncation after steps 7 and 15
    assert np.all(tr.terminated == 0.0)
    for t in range(9):
        same = np.allclose(tr.next_obs[t], tr.obs[t + 1])
        assert same == (t != 7), t  # within an episode next_obs[t] is obs[t+1]; at the cut it is not
    # The stored final observation is one legal move from the last one (a unit step = 2/N in obs).
    assert np.all(np.abs(tr.next_obs[7] - tr.obs[7]) <= 2 / 4 + 1e-6)


def test_finished_envs_restart_from_the_reset_pool_which_is_redrawn_every_reset_refresh_steps():
    config = Config(env_kwargs={"size": 4}, num_envs=3, eval_every=24, total_steps=24, start_steps=10_000, batch_size=4, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), reset_refresh=5, algo_kwargs=dict(n_local=1, n_global=1))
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
    config = Config(env=env, num_envs=2, eval_every=8, total_steps=8, episode_length=3, start_steps=10_000, batch_size=4, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), backend="positional" if env == "halfcheetah" else "mjx", algo_kwargs=dict(n_local=2, n_global=2))
    tr, state = _collect(config)
    assert tr.obs.shape[-1] == make_trainer(config).env_info.observation_size
    assert np.all(np.isfinite(tr.next_obs))
    # halfcheetah never terminates: the cut at step 3 is truncation, stored with terminated=0
    # and a final obs that is not the reset obs of the next episode.
    if env == "halfcheetah":
        assert np.all(tr.terminated == 0.0)
        assert not np.allclose(tr.next_obs[2], tr.obs[3])
        np.testing.assert_allclose(tr.next_obs[1], tr.obs[2])
    assert int(state.env_steps) == 8


def test_running_observation_statistics_match_numpy():
    from zospi_jax.core.normalization import init_stats, normalize, update_stats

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
    config = Config(env_kwargs={"size": 8}, total_steps=800, eval_every=400, start_steps=400, eval_episodes=4, batch_size=32, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1, normalize_obs=True, algo_kwargs=dict(n_local=4, n_global=4))
    from zospi_jax import train

    result = train(config, progress=False)
    assert float(result.state.obs_stats.count) == 800
    # Maze positions are uniform-ish over [-1, 1]^2: std well away from 1 and mean near 0.
    std = np.sqrt(np.asarray(result.state.obs_stats.m2) / 800)
    assert np.all(std > 0.2) and np.all(std < 0.9)
    assert np.isfinite(result.metrics["eval_return"]).all()


class _Countdown:
    """Episodes of a random length in [1, 9] (drawn at reset), reward 1 per step: the return of
    an episode is its length, and an evaluation that stops with the last episode runs
    max(lengths) steps."""

    def reset(self, rng):
        from brax.envs.base import State

        left = jax.random.randint(rng, (), 1, 10).astype(np.float32)
        zero = jax.numpy.zeros((), np.float32)
        return State(pipeline_state=None, obs=left[None], reward=zero, done=zero, metrics={}, info={})

    def step(self, state, action):
        left = state.obs[0] - 1.0
        return state.replace(obs=left[None], reward=jax.numpy.ones((), np.float32) + 0.0 * action[0],
                             done=(left <= 0).astype(np.float32))


def test_evaluation_stops_with_the_last_episode_and_masks_rewards_after_each_end():
    from zospi_jax.trainer import greedy_episodes

    env = _Countdown()
    run = jax.jit(lambda keys, cap: greedy_episodes(env, lambda obs: obs * 0.0, jax.vmap(env.reset)(keys), cap),
                  static_argnums=1)
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    lengths = np.asarray(jax.vmap(env.reset)(keys).obs[:, 0])
    assert lengths.max() < 20 and len(set(lengths)) > 1
    returns, steps = run(keys, 20)
    np.testing.assert_array_equal(returns, lengths)  # nothing counted after an episode ended
    assert int(steps) == lengths.max()  # stopped with the last one, not at the cap of 20
    returns, steps = run(keys, 3)  # the cap cuts longer episodes
    np.testing.assert_array_equal(returns, np.minimum(lengths, 3))
    assert int(steps) == 3
    # A population (vmap over members) runs until every member's episodes have ended.
    member_keys = jax.random.split(jax.random.PRNGKey(4), 12).reshape(2, 6, 2)
    member_returns, member_steps = jax.vmap(lambda k: run(k, 20))(member_keys)
    member_lengths = np.asarray(jax.vmap(jax.vmap(env.reset))(member_keys).obs[..., 0])
    np.testing.assert_array_equal(member_returns, member_lengths)
    np.testing.assert_array_equal(member_steps, member_lengths.max(axis=1))


def test_trainer_evaluation_equals_a_fixed_length_rollout_of_the_greedy_policy():
    config = Config(env_kwargs={"size": 8}, num_envs=2, eval_every=8, total_steps=8, start_steps=10_000, batch_size=4, eval_episodes=5, actor_hidden=(8,), critic_hidden=(8,), algo_kwargs=dict(n_local=1, n_global=1))
    trainer, hp = make_trainer(config), config.hyperparams()
    env, length = trainer.env_info.env, trainer.env_info.episode_length
    for seed in range(2):
        state = trainer.init(jax.random.PRNGKey(seed), hp)
        key = jax.random.PRNGKey(10 + seed)
        returns = jax.jit(trainer.evaluate)(state.actor_params, key, state.obs_stats)
        # Reference: every episode stepped the full time limit, rewards masked after its end.
        s = jax.vmap(env.reset)(jax.random.split(key, config.eval_episodes))
        expected, alive = np.zeros(config.eval_episodes), np.ones(config.eval_episodes)
        for _ in range(length):
            s = jax.vmap(env.step)(s, trainer.policy(state.actor_params, state.obs_stats, s.obs))
            expected += alive * np.asarray(s.reward)
            alive *= 1.0 - np.asarray(s.done)
        np.testing.assert_allclose(returns, expected, rtol=1e-5, atol=1e-5)


def test_env_info_observation_size_is_the_one_brax_reports():
    # EnvInfo traces reset for the size; brax's property runs one. Same answer (cheap envs here;
    # the brax tasks' observations are checked against it in test_locomotion.py).
    from zospi_jax.envs import MAZE, PROBE_ENVS, make_env

    for name in (MAZE, *PROBE_ENVS):
        info = make_env(name)
        assert info.observation_size == info.env.observation_size == info.raw.observation_size, name
