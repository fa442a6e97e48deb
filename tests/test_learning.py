"""Known-answer learning, the maze, determinism and the single trace of the jitted step.

Thresholds were measured on the 2-core CPU (seeds as below) and set with a margin:
* probe_two_peak (optimum a=0.8, a trap at a=-0.5): the settings and rates of
  ``experiments/probes.py`` (docs/results/probes.md, 16 seeds at its shared small scale); the
  tests train seeds 0-7 of the same settings as one vmapped population.
* probe_constant (r=1, gamma=0.9, time limit 10): Q(s, a) = 9.98-9.99 after 8000 steps; a
  time limit treated as termination would give about 4.1.
* maze N=32, 16k steps, ZOSPI seed 0: eval return 537 (random policy: about 8; optimum 572).
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.envs import make_env
from zospi_jax import Config, train
from zospi_jax.run.population import train_population
from zospi_jax.core.networks import apply_critics
from zospi_jax.trainer import make_train, make_trainer, trainer_population_axes

PROBE = dict(num_envs=8, total_steps=4000, eval_every=1000, start_steps=1000, batch_size=64, updates_per_step=4,
             eval_episodes=4, n_local=16, n_global=16, actor_hidden=(32, 32), critic_hidden=(64, 64))


def _config(**values):
    """A Config from values shared by several algorithms: each drops the others' settings."""
    return Config.from_dict(values, drop_foreign=True)


def _probe_population(variant, seeds=8):
    """Seeds 0..seeds-1 of experiments/probes.py's (variant, probe_two_peak) cell, 20k steps:
    (final greedy actions [seeds], found the optimum within its tolerance [seeds])."""
    from experiments.probes import TOLERANCE, Args, config_for

    config = config_for(variant, "probe_two_peak", Args(total_steps=20_000))
    (result,) = train_population(config, seeds=range(seeds))
    actions = jax.vmap(lambda p: make_trainer(config).nets.actor.apply(p, jnp.ones(1)))(result.state.actor_params)
    found = np.asarray(result.metrics["eval_return"])[:, -1] >= make_env("probe_two_peak").raw.success_return(
        TOLERANCE["probe_two_peak"])
    return np.asarray(actions)[:, 0], found


@pytest.mark.slow
def test_zospi_finds_the_global_peak_of_a_two_peaked_reward():
    # experiments/probes.py, 16 seeds: ZOSPI within 0.05 of a=0.8 at 20k steps in 9/16 seeds
    # (Wilson 95% [0.33, 0.77]); 11/16 end within 0.1 of it. At the interval's low end, 3 of 8.
    actions, found = _probe_population("zospi")
    assert found.sum() >= 3
    assert np.sum(np.abs(actions - 0.8) < 0.1) >= 4


def test_gradient_ascent_gets_stuck_on_the_two_peaked_reward():
    # experiments/probes.py, 16 seeds: TD3 ends within 0.1 of the low peak a=-0.5 in 11/16
    # seeds (Wilson 95% [0.44, 0.86]), at the optimum in 5/16. At the interval's low end, 3 of 8.
    actions, found = _probe_population("td3")
    assert np.sum(np.abs(actions + 0.5) < 0.1) >= 3
    assert found.sum() <= 5


def test_q_bootstraps_through_truncation():
    config = _config(env="probe_constant", algo="td3", gamma=0.9, tau=0.05, **{**PROBE, "total_steps": 8000})
    result = train(config, progress=False)
    q = apply_critics(make_trainer(config).nets.critic, result.state.critic_params, jnp.ones(1), jnp.zeros(1))
    np.testing.assert_allclose(np.asarray(q), 10.0, atol=0.5)


MAZE = dict(total_steps=16_000, eval_every=4000, start_steps=4000, eval_episodes=32)


@pytest.mark.slow
def test_zospi_learns_the_maze(optimised):
    result = optimised(f"""
import json
from zospi_jax.envs import make_env
from zospi_jax import Config, train
from zospi_jax.run.population import train_population
result = train(Config.from_dict(dict(algo="zospi", **{MAZE!r})), progress=False)
print(json.dumps(dict(eval_return=result.metrics["eval_return"].tolist(),
                      optimal_return=float(result.summary["optimal_return"]))))
""")
    random_return = result["eval_return"][0]  # before any update: the initial policy
    assert random_return < 60
    assert result["eval_return"][-1] > 400
    assert result["optimal_return"] > 540


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_td3_and_ddpg_learn_something_on_the_maze(algo):
    result = train(_config(algo=algo, **MAZE), progress=False)
    assert result.metrics["eval_return"][-1] > result.metrics["eval_return"][0] + 200
    assert np.all(np.isfinite(result.metrics["critic_loss"]))


SMALL = dict(total_steps=1200, eval_every=400, start_steps=400, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32,
             n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1)


def test_same_seed_same_result_and_different_seed_differs():
    a = train(Config.from_dict(dict(seed=3, **SMALL)), progress=False)
    b = train(Config.from_dict(dict(seed=3, **SMALL)), progress=False)
    c = train(Config.from_dict(dict(seed=4, **SMALL)), progress=False)
    chex.assert_trees_all_equal(a.state.actor_params, b.state.actor_params)
    np.testing.assert_array_equal(a.metrics["eval_return"], b.metrics["eval_return"])
    assert not np.array_equal(np.asarray(jax.tree.leaves(a.state.actor_params)[0]),
                              np.asarray(jax.tree.leaves(c.state.actor_params)[0]))


@pytest.mark.parametrize("algo", ["zospi", "td3", "ddpg"])
def test_training_chunk_traces_once(algo, chunk_traced_once):
    chunk, state, hp = chunk_traced_once(_config(algo=algo, **SMALL))
    for _ in range(3):
        state, metrics = chunk(state, hp)
    assert int(state.env_steps) == 1200 and int(state.update_steps) > 0


def test_fully_jitted_train_equals_the_python_loop_and_vmaps_over_seeds():
    config = Config.from_dict(SMALL)
    hp = config.hyperparams()
    loop = train(config, progress=False)
    state, metrics = jax.jit(make_train(config))(jax.random.PRNGKey(config.seed), hp)
    np.testing.assert_allclose(np.asarray(metrics.eval_return), loop.metrics["eval_return"], rtol=1e-4, atol=1e-3)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    batched_hp = jax.tree.map(lambda x: jnp.stack([x, 2 * x]), hp)
    _, pop_metrics = jax.jit(jax.vmap(make_train(config)))(keys, batched_hp)
    assert pop_metrics.eval_return.shape == (2, config.num_chunks)


@pytest.mark.parametrize("algo", ["td3", "zospi"])
def test_a_population_trained_chunk_by_chunk_keeps_the_schedule_conds_and_equals_vmapped_train(algo):
    # The schedule's lax.conds (learning starts, TD3's delayed actor, target updates, the reset
    # pool's redraw) branch on
    # the step counters; vmap turns a cond on a batched predicate into a select that runs both
    # branches. trainer_population_axes keeps the counters unbatched for a materialised population.
    config = _config(algo=algo, **SMALL)
    trainer, hp = make_trainer(config), config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    axes = trainer_population_axes(trainer, hp)
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None), out_axes=axes))(keys, hp)
    chunk = jax.vmap(trainer.train_chunk, in_axes=(axes, None), out_axes=(axes, 0))

    def conds(fn, *args):
        return str(jax.make_jaxpr(fn)(*args)).count(" cond[")

    # Four schedule conds stay conds: those three and the reset pool's redraw.
    shared = conds(chunk, state, hp)
    assert shared >= 4
    batched = jax.vmap(trainer.init, in_axes=(0, None))(keys, hp)  # counters with a population axis
    assert conds(jax.vmap(trainer.train_chunk, in_axes=(0, None)), batched, hp) <= shared - 4

    chunk = jax.jit(chunk)
    returns = []
    for _ in range(config.num_chunks):
        state, metrics = chunk(state, hp)
        returns.append(metrics.eval_return)
    _, whole = jax.jit(jax.vmap(make_train(config), in_axes=(0, None)))(keys, hp)
    np.testing.assert_allclose(np.stack(returns, axis=1), whole.eval_return, rtol=1e-4, atol=1e-3)
    assert int(state.env_steps) == config.total_steps
