"""The training step's named stages, each on its own: collect (behaviour action, batched env
step, replay insert) and learn (warm-up, critic and actor updates, Polyak targets). The
evaluation stage is checked against a hand-rolled rollout in test_envs.py."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from zospi_jax import Config
from zospi_jax.trainer import make_collect, make_init, make_learn, make_parts

SMALL = dict(env_kwargs={"size": 8}, num_envs=3, eval_every=24, total_steps=240, start_steps=6, batch_size=4, buffer_size=64,
             eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2, updates_per_step=2)


def _config(**values):
    """A Config from values shared by several algorithms: each drops the others' settings."""
    return Config.from_dict(values, drop_foreign=True)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_collect_steps_every_env_once_and_stores_the_true_transition():
    config = Config.from_dict(SMALL)
    parts = make_parts(config)
    state = make_init(parts)(jax.random.PRNGKey(0), config.hyperparams())
    collect = jax.jit(make_collect(parts).collect)
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    after, transition, done = collect(state, config.hyperparams(), keys[0], keys[1])
    assert int(after.env_steps) == config.num_envs and int(after.update_steps) == 0
    # The transition starts at the envs' observations and ends at the stepped ones (no reset
    # happened on the first step of an episode of 16 steps).
    np.testing.assert_array_equal(transition.obs, state.env_state.obs)
    assert not np.any(np.asarray(done))
    np.testing.assert_array_equal(transition.next_obs, after.env_state.obs)
    # Warm-up: uniform actions, inside the box; the replay holds the num_envs transitions.
    assert np.all(np.abs(np.asarray(transition.action)) <= 1.0)
    stored = after.replay.experience
    np.testing.assert_array_equal(np.asarray(stored.obs)[0, : config.num_envs], np.asarray(transition.obs))
    assert int(after.replay.current_index) == config.num_envs
    # Nothing but the env, the replay and the counters moved.
    for a, b in zip(_leaves((state.actor_params, state.critic_params, state.actor_opt)),
                    _leaves((after.actor_params, after.critic_params, after.actor_opt))):
        np.testing.assert_array_equal(a, b)


def test_behaviour_action_is_the_actor_plus_clipped_noise_after_warm_up():
    config = Config.from_dict(dict(**SMALL, expl_noise=0.0))
    parts = make_parts(config)
    state = make_init(parts)(jax.random.PRNGKey(0), config.hyperparams())
    act = make_collect(parts).behaviour_action
    obs = state.env_state.obs
    greedy = parts.nets.actor.apply(state.actor_params, obs)
    noiseless = act(jax.random.PRNGKey(3), state.actor_params, obs, config.hyperparams(), jnp.asarray(False))
    np.testing.assert_allclose(noiseless, greedy, rtol=1e-6)
    warm_up = act(jax.random.PRNGKey(3), state.actor_params, obs, config.hyperparams(), jnp.asarray(True))
    assert not np.allclose(warm_up, greedy)


def _filled_state(config):
    parts = make_parts(config)
    hp = config.hyperparams()
    state = make_init(parts)(jax.random.PRNGKey(0), hp)
    collect = jax.jit(make_collect(parts).collect)
    for k in jax.random.split(jax.random.PRNGKey(1), 4):  # 12 env steps: past start_steps=6
        state, _, _ = collect(state, hp, k, k, k)
    return parts, hp, state


def test_learn_does_nothing_during_warm_up():
    config = Config.from_dict({**SMALL, "start_steps": 1000})
    parts, hp, state = _filled_state(config)
    after, losses, learned, diagnostics, actor_steps = jax.jit(make_learn(parts).learn)(state, hp, jax.random.PRNGKey(2))
    assert float(learned) == 0.0 and int(after.update_steps) == 0 and float(actor_steps) == 0.0
    np.testing.assert_array_equal(np.asarray(diagnostics), np.zeros(len(parts.algorithm.diagnostics)))
    np.testing.assert_array_equal(np.asarray(losses), np.zeros(3))
    for a, b in zip(_leaves(state), _leaves(after)):
        np.testing.assert_array_equal(a, b)


def test_learn_runs_updates_per_step_updates_and_polyak_averages_the_targets():
    config = Config.from_dict({**SMALL, "algo": "td3", "updates_per_step": 1, "actor_every": 1, "target_every": 1, "tau": 0.25},
                              drop_foreign=True)  # SMALL's zospi sizes are not td3's
    parts, hp, state = _filled_state(config)
    after, losses, learned, diagnostics, actor_steps = jax.jit(make_learn(parts).learn)(state, hp, jax.random.PRNGKey(2))
    assert float(learned) == 1.0 and int(after.update_steps) == 1 and np.all(np.isfinite(np.asarray(losses)))
    assert float(actor_steps) == 1.0 and np.all(np.isfinite(np.asarray(diagnostics)))
    # One update with every step an actor and target step: target' = tau * online' + (1 - tau) * target.
    expected = optax.incremental_update(after.critic_params, state.critic_target, 0.25)
    for a, b in zip(_leaves(after.critic_target), _leaves(expected)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    for a, b in zip(_leaves(after.actor_target), _leaves(state.actor_target)):
        assert not np.array_equal(a, b)  # the actor stepped, and its target followed
    two = Config.from_dict({**SMALL, "algo": "td3", "updates_per_step": 3}, drop_foreign=True)
    parts, hp, state = _filled_state(two)
    after, _, _, _, actor_steps = jax.jit(make_learn(parts).learn)(state, hp, jax.random.PRNGKey(2))
    assert int(after.update_steps) == 3 and float(actor_steps) == 2.0  # td3: the actor on updates 0 and 2


def _count_steps(config, updates: int = 6):
    """Actor steps and target updates over ``updates`` single updates, read off the parameters."""
    parts, hp, state = _filled_state(config)
    update = jax.jit(make_learn(parts).update)
    actor, target = 0, 0
    for key in jax.random.split(jax.random.PRNGKey(5), updates):
        after, _ = update(state, key, hp)
        actor += not all(np.array_equal(a, b) for a, b in zip(_leaves(state.actor_params), _leaves(after.actor_params)))
        target += not all(np.array_equal(a, b) for a, b in zip(_leaves(state.critic_target), _leaves(after.critic_target)))
        state = after
    return actor, target


def test_every_algorithm_steps_its_actor_and_targets_on_its_own_schedule():
    # The defaults: ZOSPI's actor on every update and its targets every 2 (the authors' code),
    # TD3 both every 2, DDPG and ZOSPI-UCB both on every update.
    assert _count_steps(_config(**SMALL, algo="zospi")) == (6, 3)
    assert _count_steps(_config(**SMALL, algo="td3")) == (3, 3)
    assert _count_steps(_config(**SMALL, algo="ddpg")) == (6, 6)
    assert _count_steps(_config(**SMALL, algo="zospi_ucb")) == (6, 6)
    # Each is a setting of its own: TD3 with ZOSPI's schedule, ZOSPI with TD3's.
    assert _count_steps(_config(**SMALL, algo="td3", actor_every=1)) == (6, 3)
    assert _count_steps(_config(**SMALL, algo="zospi", algo_kwargs={"actor_every": 2})) == (3, 3)
    assert _count_steps(_config(**SMALL, algo="zospi_ucb", target_every=3)) == (6, 2)


def test_the_older_policy_delay_sets_each_algorithms_own_schedule():
    from zospi_jax.algos import get_algorithm

    def schedule(**values):
        config = Config.from_dict(values)
        s = get_algorithm(config.algo).schedule(config)
        return s.actor_every, s.target_every

    # policy_delay was one shared field: TD3 delayed its actor and targets by it, ZOSPI its targets.
    assert schedule(algo="td3", policy_delay=3) == (3, 3)
    assert schedule(algo="zospi", policy_delay=3) == (1, 3)
    assert schedule(algo="ddpg", policy_delay=3) == (1, 1)  # it never changed DDPG
    assert schedule(algo="td3", policy_delay=3, algo_kwargs={"actor_every": 1}) == (1, 3)  # the new name wins
    assert Config.from_dict(dict(algo="td3", policy_delay=2)) == Config(algo="td3")
