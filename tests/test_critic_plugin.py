"""The critic is a plug-in: a REDQ-like algorithm from outside the package (tests/plugins/redq_critic.py:
N LayerNorm critics, a random pair in the target) trains on a probe and as a population, saves,
evaluates and resumes, and touches no file of the package. Also: targets move only where the
algorithm reads them (SAC keeps no target actor in step)."""

import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from zospi_jax import Config, train

sys.path.insert(0, str(Path(__file__).parent / "plugins"))
import redq_critic  # noqa: E402  (registers redq_like)

# probe_quadratic: one step, reward 1 - (a - 0.5)^2 (best 1.0); seed 0's untrained actor scores about 0.52.
PROBE = dict(env="probe_quadratic", num_envs=8, total_steps=4000, eval_every=1000, start_steps=1000, batch_size=64,
             updates_per_step=4, eval_episodes=4, actor_hidden=(32, 32), critic_hidden=(32, 32), buffer_size=4000)


def test_the_plugins_critics_are_its_own_and_its_target_takes_a_random_pair():
    from zospi_jax.trainer import make_trainer

    trainer = make_trainer(Config.from_dict(dict(algo="redq_like", **PROBE)))
    state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), trainer.config.hyperparams())
    layers = state.critic_params["params"]
    assert any(name.startswith("LayerNorm") for name in layers)
    assert {leaf.shape[0] for leaf in jax.tree.leaves(state.critic_params)} == {redq_critic.N_CRITICS}
    # The target: the min over two of the N target critics, a different pair per key.
    import jax.numpy as jnp

    from zospi_jax.algos import LearnerView

    nets = trainer.nets
    params = trainer.init(jax.random.PRNGKey(0), trainer.config.hyperparams())
    offsets = jnp.arange(redq_critic.N_CRITICS, dtype=jnp.float32) * 10.0  # critic k returns about Q + 10 k
    critic = jax.tree.map(lambda p: p, params.critic_params)
    bias = critic["params"]["Dense_2"]["bias"]
    critic["params"]["Dense_2"]["bias"] = bias + offsets[:, None]
    view = LearnerView(params.actor_params, params.actor_params, critic, critic, None)
    next_value = redq_critic.random_pair_next_value(nets, trainer.config)
    hp = trainer.config.hyperparams()
    obs = jnp.zeros((3, 1))
    all_q = jnp.stack([nets.critic.apply(jax.tree.map(lambda p: p[k], critic), obs, jnp.zeros((3, 1)))
                       for k in range(redq_critic.N_CRITICS)])
    chosen = set()
    for seed in range(12):
        value = next_value(view, obs, jax.random.PRNGKey(seed), hp.replace(algo={**hp.algo, "target_noise": jnp.float32(0.0)}))
        nearest = int(np.argmin(np.abs(np.asarray(all_q[:, 0]) - float(value[0]))))
        assert nearest < redq_critic.N_CRITICS - 1  # never the largest: the min of two distinct critics
        chosen.add(nearest)
    assert len(chosen) >= 3  # pairs vary with the key


def test_it_trains_on_a_probe_as_a_population_saves_evaluates_and_resumes(tmp_path):
    from zospi_jax.analysis.evaluate_saved import evaluate_saved
    from zospi_jax.run.population import member_metrics, train_population

    straight = train(Config.from_dict(dict(algo="redq_like", **PROBE)), run_dir=tmp_path / "straight", progress=False)
    returns = np.asarray(straight.metrics["eval_return"])
    assert returns[-1] > 0.95 and returns[-1] > returns[0] + 0.3, returns  # it learns the probe
    assert evaluate_saved(tmp_path / "straight", episodes=4)["return_mean"] == pytest.approx(returns[-1], abs=0.05)
    first = train(Config.from_dict(dict(algo="redq_like", **{**PROBE, "total_steps": 2000})), run_dir=tmp_path / "resumed",
                  progress=False, tensorboard=False)
    assert len(first.metrics["eval_return"]) == 2
    resumed = train(Config.from_dict(dict(algo="redq_like", **PROBE)), resume_from=tmp_path / "resumed", progress=False)
    np.testing.assert_array_equal(np.asarray(resumed.metrics["eval_return"]), returns)  # bit for bit
    rows = member_metrics(train_population(Config.from_dict(dict(algo="redq_like", **{**PROBE, "total_steps": 2000})), seeds=[0, 1]))
    assert sorted(rows) == [0, 1] and all(np.all(np.isfinite(r["eval_return"])) for r in rows.values())
    # Member 0 of the population is seed 0's run: the evaluations of the first two of the straight run,
    # up to float rounding (the vmapped program may round otherwise, as tests/test_population.py allows).
    np.testing.assert_allclose(rows[0]["eval_return"], returns[:2], rtol=1e-5, atol=1e-5)


def test_targets_move_only_where_the_algorithm_reads_them():
    from zospi_jax.trainer import make_learn, make_trainer

    for algo, actor_target_moves in (("sac", False), ("td3", True)):
        config = Config.from_dict({**PROBE, "algo": algo, "updates_per_step": 1, "target_every": 1, "actor_every": 1},
                                  drop_foreign=True)
        trainer = make_trainer(config)
        hp = config.hyperparams()
        state = trainer.init(jax.random.PRNGKey(0), hp)
        state = trainer.iterate(state, hp, config.start_steps // config.num_envs + 1)[0]
        before = state
        after = jax.jit(trainer.learn)(state, hp, jax.random.PRNGKey(1))[0]
        moved = any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(after.actor_target),
                                                             jax.tree.leaves(before.actor_target)))
        assert moved is actor_target_moves, algo
        assert any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(after.critic_target),
                                                            jax.tree.leaves(before.critic_target))), algo
