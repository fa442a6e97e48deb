"""ZOSPI-UCB: the vmapped ensemble, bootstrap masks, the upper bound, the sampled-max target.

Learning threshold measured on the 2-core CPU (maze N=16, 8000 steps, 32x32 nets, 16+16
candidates, K=5): final greedy return 284.6 / 261.6 / 285.6 on seeds 0 / 1 / 2 (optimum
292.1; the initial policy: about 2). The test asks for > 200 on seed 0.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config, ConfigError
from zospi_jax.algos import LearnerView, Networks, Transition, get_algorithm, make_critic_loss
from zospi_jax.algos.zospi import make_actor_loss as make_zospi_actor_loss
from zospi_jax.algos.zospi_ucb import make_ucb_actor_loss
from zospi_jax.core.bootstrap import (draw_masks, masked_ensemble_loss, sampled_max_next_value, uniform_target_actions,
                                 upper_confidence_bound)
from zospi_jax.core.networks import Actor, Critic, apply_critics, init_critics

K, B, N_SAMPLES, OBS, ACT = 4, 6, 5, 2, 2


def _nets():
    return Networks(actor=Actor((8,), ACT), critic=Critic((8,)), action_low=-1.0, action_high=1.0)


def _ensemble(key=0):
    return init_critics(Critic((8,)), jax.random.PRNGKey(key), K, jnp.zeros(OBS), jnp.zeros(ACT))


def _member(params, k):
    return jax.tree.map(lambda p: p[k], params)


def test_vmapped_ensemble_equals_a_loop_over_members():
    critic, params = Critic((8,)), _ensemble()
    obs, action = jax.random.normal(jax.random.PRNGKey(1), (B, OBS)), jax.random.uniform(jax.random.PRNGKey(2), (B, ACT))
    q = jax.jit(apply_critics, static_argnums=0)(critic, params, obs, action)
    # The references are Python loops, jitted only to keep the test fast.
    looped = jax.jit(lambda p: jnp.stack([critic.apply(_member(p, k), obs, action) for k in range(K)]))(params)
    assert q.shape == (K, B)
    np.testing.assert_allclose(q, looped, rtol=1e-6, atol=1e-6)
    # Members are initialised independently, so they disagree (the ensemble has a spread).
    assert float(jnp.min(jnp.std(q, axis=0))) > 1e-3

    # The target's per-member samples: member k scores only actions[k], in one vmapped call.
    actions = uniform_target_actions(jax.random.PRNGKey(3), K, B, N_SAMPLES, ACT, -1.0, 1.0)
    value = jax.jit(sampled_max_next_value)(params, obs, actions)
    by_hand = jax.jit(lambda p: jnp.stack([
        jnp.max(jnp.stack([critic.apply(_member(p, k), obs, actions[k, :, i]) for i in range(N_SAMPLES)]), axis=0)
        for k in range(K)]))(params)
    np.testing.assert_allclose(value, by_hand, rtol=1e-6, atol=1e-6)


def test_upper_bound_is_mean_plus_phi_times_population_std():
    # Column 0: 1, 3, 5 -> mean 3, var (4 + 0 + 4) / 3 = 8/3; column 1: 2, 2, 8 -> mean 4,
    # var (4 + 4 + 16) / 3 = 8. Eq. 4 divides by K (not K - 1).
    q = jnp.array([[1.0, 2.0], [3.0, 2.0], [5.0, 8.0]])
    expected = np.array([3.0 + 2.0 * np.sqrt(8.0 / 3.0), 4.0 + 2.0 * np.sqrt(8.0)])
    np.testing.assert_allclose(upper_confidence_bound(q, jnp.float32(2.0)), expected, rtol=1e-6)
    np.testing.assert_allclose(upper_confidence_bound(q, jnp.float32(0.0)), [3.0, 4.0], rtol=1e-6)


def test_masked_loss_by_hand_and_a_critic_keeping_nothing_adds_zero():
    q = jnp.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    target = jnp.array([0.0, 0.0, 1.0])
    mask = jnp.array([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    # Critic 0 keeps transitions 0 and 2: ((1 - 0)^2 + (3 - 1)^2) / 2 = 2.5; critic 1 keeps none.
    assert float(masked_ensemble_loss(q, target, mask)) == pytest.approx(2.5)


def test_masks_drop_exactly_the_masked_transitions_from_each_critics_loss():
    nets, params = _nets(), _ensemble()
    actor_params = nets.actor.init(jax.random.PRNGKey(4), jnp.zeros(OBS))
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    mask = (jax.random.uniform(keys[0], (B, K)) < 0.5).astype(jnp.float32).at[:, 0].set(1.0).at[0].set(0.0)
    batch = Transition(obs=jax.random.normal(keys[1], (B, OBS)), action=jax.random.uniform(keys[2], (B, ACT)),
                       reward=jax.random.normal(keys[3], (B,)), next_obs=jnp.zeros((B, OBS)),
                       terminated=jnp.zeros(B), mask=mask)
    config = Config(algo="zospi_ucb", algo_kwargs=dict(ensemble_size=K, n_global=N_SAMPLES))
    loss_fn = make_critic_loss(nets, get_algorithm(config.algo).make_next_value(nets, config))
    hp, key = config.hyperparams(), jax.random.PRNGKey(6)
    view = LearnerView(actor_params, actor_params, params, params, None)
    grad = jax.jit(jax.grad(lambda p, b: loss_fn(p, view, b, key, hp)[0]))

    # Transition 0 is masked out of every critic: changing its reward changes no gradient.
    moved = batch.replace(reward=batch.reward.at[0].add(100.0))
    chex.assert_trees_all_close(grad(params, batch), grad(params, moved), atol=1e-6)

    # Transition 1: its reward moves exactly the critics whose mask keeps it.
    moved = batch.replace(reward=batch.reward.at[1].add(100.0))
    diff = jax.tree.map(lambda a, b: jnp.max(jnp.abs(a - b).reshape(K, -1), axis=1), grad(params, batch),
                        grad(params, moved))
    changed = np.max(np.stack(jax.tree.leaves(diff)), axis=0) > 1e-4
    np.testing.assert_array_equal(changed, np.asarray(mask[1]) > 0)

    # Each critic's loss is the plain mean squared error over the transitions it keeps.
    loss = jax.jit(loss_fn)(params, view, batch, key, hp)[0]
    q = apply_critics(nets.critic, params, batch.obs, batch.action)
    actions = uniform_target_actions(key, K, B, config.algo_settings.target_samples, ACT, -1.0, 1.0)
    target = batch.reward + hp.gamma * sampled_max_next_value(params, batch.next_obs, actions)
    by_hand = sum(float(jnp.mean(((q[k] - target[k]) ** 2)[mask[:, k] > 0])) for k in range(K))
    assert float(loss) == pytest.approx(by_hand, rel=1e-5)


def test_sampled_max_target_is_each_critics_max_over_its_own_sampled_actions():
    critic, params = Critic((8,)), _ensemble(7)
    next_obs = jax.random.normal(jax.random.PRNGKey(8), (B, OBS))
    actions = uniform_target_actions(jax.random.PRNGKey(9), K, B, N_SAMPLES, ACT, -1.0, 1.0)
    best = jax.jit(sampled_max_next_value)(params, next_obs, actions)  # [K, B]
    singles = jax.jit(lambda p: jnp.stack([
        jax.vmap(critic.apply)(p, jnp.broadcast_to(next_obs, (K, B, OBS)), actions[:, :, i])
        for i in range(N_SAMPLES)]))(params)  # [n, K, B]
    # Critic k's value is at least that of every action sampled for it (not a mean, not another
    # critic's samples) ...
    assert bool(jnp.all(best[None] >= singles - 1e-6))
    # ... and it is attained: the max is one of the sampled actions' values, not a bound.
    np.testing.assert_allclose(best, jnp.max(singles, axis=0), rtol=1e-6)
    assert bool(jnp.all(jnp.abs(singles - best[None]).min(axis=0) < 1e-6))


def test_policy_target_rows_keep_the_unmasked_min_target_loss():
    # zospi/td3 (smoothing) and ddpg (none): loss = sum_k mean_b (Q_k - y)^2 with
    # y = r + gamma (1 - d) min_k Q'_k(s', clip(pi'(s') + clip(noise))), no mask involved.
    nets = _nets()
    critic_params = init_critics(nets.critic, jax.random.PRNGKey(20), 2, jnp.zeros(OBS), jnp.zeros(ACT))
    actor_params = nets.actor.init(jax.random.PRNGKey(21), jnp.zeros(OBS))
    keys = jax.random.split(jax.random.PRNGKey(22), 5)
    batch = Transition(obs=jax.random.normal(keys[0], (B, OBS)), action=jax.random.uniform(keys[1], (B, ACT)),
                       reward=jax.random.normal(keys[2], (B,)), next_obs=jax.random.normal(keys[3], (B, OBS)),
                       terminated=jnp.zeros(B).at[0].set(1.0))
    for algo, smoothing in [("td3", True), ("ddpg", False)]:
        config = Config(algo=algo)
        algorithm = get_algorithm(algo)
        hp = config.hyperparams()
        members = jax.tree.map(lambda p: p[:algorithm.schedule(config).num_critics], critic_params)
        view = LearnerView(actor_params, actor_params, members, members, None)
        loss = jax.jit(make_critic_loss(nets, algorithm.make_next_value(nets, config)))(members, view, batch, keys[4],
                                                                                        hp)[0]
        next_action = nets.actor.apply(actor_params, batch.next_obs)
        if smoothing:
            noise = jnp.clip(0.2 * jax.random.normal(keys[4], next_action.shape), -0.5, 0.5)
            next_action = jnp.clip(next_action + noise, -1.0, 1.0)
        next_q = jnp.min(apply_critics(nets.critic, members, batch.next_obs, next_action), axis=0)
        y = batch.reward + 0.99 * (1.0 - batch.terminated) * next_q
        q = apply_critics(nets.critic, members, batch.obs, batch.action)
        assert float(loss) == pytest.approx(float(jnp.sum(jnp.mean((q - y) ** 2, axis=1))), rel=1e-5), algo


def test_masks_are_bernoulli_with_a_traced_probability():
    masks = jax.jit(jax.vmap(lambda p: draw_masks(jax.random.PRNGKey(0), p, 4000, 5)))(jnp.array([0.5, 0.8]))
    assert masks.shape == (2, 4000, 5) and set(np.unique(masks)) == {0.0, 1.0}
    np.testing.assert_allclose(masks.mean(axis=(1, 2)), [0.5, 0.8], atol=0.02)


def test_actor_step_ranks_candidates_by_the_upper_bound():
    nets = _nets()
    config = Config(algo="zospi_ucb", algo_kwargs=dict(ensemble_size=K, n_local=8, n_global=8))
    actor_params = nets.actor.init(jax.random.PRNGKey(10), jnp.zeros(OBS))
    obs, key = jax.random.normal(jax.random.PRNGKey(11), (B, OBS)), jax.random.PRNGKey(12)
    ucb = jax.jit(make_ucb_actor_loss(nets, config))
    mean = jax.jit(make_zospi_actor_loss(nets, config.replace(algo="zospi").with_settings(zo_score="mean")))
    hp = config.hyperparams()
    params = _ensemble(13)
    # phi = 0: Q+ is the ensemble mean, so the same candidates win as with zo_score=mean.
    view = LearnerView(actor_params, actor_params, params, params, None)
    zero = ucb(actor_params, view, obs, key, hp.replace(algo={**hp.algo, "phi": jnp.float32(0.0)}))
    by_mean = mean(actor_params, view, obs, key, hp)
    chex.assert_trees_all_close((zero[0], zero[1]["q"], zero[1]["zo_gain"]),
                                (by_mean[0], by_mean[1]["q"], by_mean[1]["zo_gain"]), rtol=1e-6)
    # phi > 0: the best score is the max over candidates of mean + phi * std >= the best mean.
    assert float(ucb(actor_params, view, obs, key, hp.replace(algo={**hp.algo, "phi": jnp.float32(3.0)}))[1]["q"]) > float(zero[1]["q"])


BAD_UCB = [
    (dict(ensemble_size=1), "ensemble_size must be >= 2"),
    (dict(ensemble_size=0), "ensemble_size must be >= 2"),
    (dict(mask_prob=0.0), "mask_prob must be in (0, 1]"),
    (dict(mask_prob=1.5), "mask_prob must be in (0, 1]"),
    (dict(phi=-1.0), "phi must be a finite number >= 0"),
    (dict(phi=float("inf")), "phi must be a finite number >= 0"),
    (dict(n_target_samples=-1), "n_target_samples must be >= 0"),
    (dict(n_global=0, n_local=4), "n_target_samples must be >= 1"),
    (dict(n_global=0, n_local=0), "zero candidates"),
]


@pytest.mark.parametrize("values,message", BAD_UCB)
def test_bad_ucb_settings_are_refused(values, message):
    with pytest.raises(ConfigError) as err:
        Config.from_dict(dict(algo="zospi_ucb", **values))
    assert message in str(err.value)
    # They are zospi_ucb's own settings: given to an algorithm that does not declare them, an error
    # that says whose they are; from a layer shared by several algorithms, dropped.
    with pytest.raises(ConfigError, match=r"algo td3 does not declare .*of zospi"):
        Config.from_dict(dict(algo="td3", **values))
    assert Config.from_dict({"algo": "td3", **values}, drop_foreign=True).algo_kwargs == ()


def test_ucb_fields_static_and_traced():
    config = Config(algo="zospi_ucb", algo_kwargs=dict(ensemble_size=3, n_global=7))
    assert config.algo_settings.target_samples == 7
    assert config.with_settings(n_target_samples=11).algo_settings.target_samples == 11
    hp = config.hyperparams()
    assert hp.algo["phi"].dtype == jnp.float32 and hp.algo["mask_prob"].dtype == jnp.float32
    schedule = get_algorithm("zospi_ucb").schedule(config)
    assert schedule.num_critics == 3 and schedule.bootstrap_masks
    assert not get_algorithm("zospi").schedule(config.replace(algo="zospi")).bootstrap_masks


SMALL = dict(total_steps=1200, eval_every=400, start_steps=400, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32,
             n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1, ensemble_size=3)


def test_ucb_chunk_traces_once_and_stores_a_mask_per_transition(chunk_traced_once):
    config = Config.from_dict(dict(algo="zospi_ucb", **SMALL, algo_kwargs=dict(mask_prob=0.6)))
    chunk, state, hp = chunk_traced_once(config)
    for _ in range(3):
        state, metrics = chunk(state, hp)
    # A new phi is a new traced value, not a new program.
    state, _ = chunk(state, hp.replace(algo={**hp.algo, "phi": jnp.float32(2.5)}))
    assert int(state.env_steps) == 1600 and int(state.update_steps) > 0
    assert jax.tree.leaves(state.critic_params)[0].shape[0] == 3
    masks = np.asarray(state.replay.experience.mask[0, :1200])
    assert masks.shape == (1200, 3) and abs(masks.mean() - 0.6) < 0.05
    assert np.isfinite(float(metrics.critic_loss))


def _nearest_region_return(size: int, step_penalty: float = 0.1, grid: int = 1000) -> float:
    """Expected return of the nearest-region policy from a uniform start, from geometry alone.

    An action moves at most one unit along each axis, so from a start at Chebyshev distance d of
    the nearest region the policy arrives on step n = ceil(d). A step earns +10 when it ends inside a
    region, so p = max(n - 1, 0) steps pay -step_penalty and the other 2N - p of the 2N steps earn
    +10. The regions are the unit squares at the edge midpoints; the mean over uniform starts is a
    midpoint rule on a grid.
    """
    n, mid = float(size), size / 2
    boxes = [((mid - 0.5, 0.0), (mid + 0.5, 1.0)), ((mid - 0.5, n - 1), (mid + 0.5, n)),
             ((0.0, mid - 0.5), (1.0, mid + 0.5)), ((n - 1, mid - 0.5), (n, mid + 0.5))]
    x, y = np.meshgrid((np.arange(grid) + 0.5) * n / grid, (np.arange(grid) + 0.5) * n / grid)
    distance = np.min([np.maximum(np.maximum.reduce([lo[0] - x, x - hi[0], np.zeros_like(x)]),
                                  np.maximum.reduce([lo[1] - y, y - hi[1], np.zeros_like(y)]))
                       for lo, hi in boxes], axis=0)
    penalised = np.maximum(np.ceil(distance) - 1, 0)
    return float(np.mean(10.0 * (2 * size - penalised) - step_penalty * penalised))


@pytest.mark.slow
def test_zospi_ucb_learns_the_maze(optimised):
    settings = dict(algo="zospi_ucb", env_kwargs={"size": 16}, total_steps=8000, eval_every=2000, start_steps=2000,
                    eval_episodes=32, batch_size=64, n_local=16, n_global=16, actor_hidden=(32, 32),
                    critic_hidden=(32, 32))
    # Two seeds in one vmapped call: a single seed's final return moves by tens with any change of
    # float rounding (a reordered sum in the critic moved one seed by 41), so the claim is the
    # seeds' mean, with a floor for each.
    result = optimised(f"""
import json
from zospi_jax import Config
from zospi_jax.run.population import member_metrics, train_population
from zospi_jax.trainer import make_trainer
config = Config.from_dict({settings!r})
metrics = member_metrics(train_population(config, seeds=[0, 1]))
print(json.dumps(dict(returns=[m["eval_return"].tolist() for m in metrics.values()],
                      optimal_return=float(make_trainer(config).env_info.raw.optimal_return()))))
""")
    returns = np.array(result["returns"])
    assert returns.shape == (2, 4)
    assert np.all(returns[:, 0] < 100)  # after 2000 steps, still the untrained policy
    assert returns[:, -1].mean() > 200 and np.all(returns[:, -1] > 150), returns
    # The env's Monte-Carlo optimum (4096 starts, standard error about 0.3) against the expectation
    # worked out from the maze's geometry.
    assert result["optimal_return"] == pytest.approx(_nearest_region_return(16), abs=1.5)
