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
