"""The zeroth-order step's switches (zo_critic, zo_center, zo_mask, global_range,
clip_candidates) and Algorithm 3 (zo_search=refine): each test fails when its switch is wired
wrong."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.algos import LearnerView, Networks
from zospi_jax.algos.zospi import make_actor_loss as make_zospi_actor_loss
from zospi_jax.config import ConfigError
from zospi_jax.core.networks import Actor, Critic, init_critics
from zospi_jax.core.sampling import refine_points, sample_candidates, zeroth_order_search
from zospi_jax.trainer import make_train

OBS, ACT, BATCH = 3, 2, 32


def _nets(critic_hidden=(16,), act=ACT):
    return Networks(Actor((16,), act), Critic(critic_hidden), -1.0, 1.0)


def _params(nets, seed):
    k_a, k_c = jax.random.split(jax.random.PRNGKey(seed))
    actor = nets.actor.init(k_a, jnp.zeros(OBS))
    critic = init_critics(nets.critic, k_c, 2, jnp.zeros(OBS), jnp.zeros(nets.actor.action_size))
    return actor, critic


def _loss(config, nets, actor, critic, actor_target, critic_target, key=0):
    obs = jax.random.normal(jax.random.PRNGKey(100), (BATCH, OBS))
    fn = make_zospi_actor_loss(nets, config)
    return fn(actor, LearnerView(actor, actor_target, critic, critic_target, None), obs, jax.random.PRNGKey(key),
              config.hyperparams())


def test_defaults_are_todays_zeroth_order_step():
    c = Config()
    assert (c.algo_settings.zo_critic, c.algo_settings.zo_center, c.algo_settings.zo_mask, c.algo_settings.global_range, c.algo_settings.clip_candidates, c.algo_settings.zo_search) == (
        "online", "online", False, 1.0, True, "sample")


@pytest.mark.parametrize("values,message", [
    (dict(zo_critic="both"), "zo_critic must be one of online, target"),
    (dict(zo_center="x"), "zo_center must be one of online, target"),
    (dict(zo_mask=1), "zo_mask must be true or false"),
    (dict(global_range=0.0), "global_range must be a positive finite number"),
    (dict(global_range=float("inf")), "global_range must be a positive finite number"),
    (dict(zo_search="cem"), "zo_search must be one of sample, refine"),
    (dict(refine_steps=0), "refine_steps must be a positive integer"),
    (dict(n_refine=0), "n_refine must be a positive integer"),
    (dict(refine_scale=-1.0), "refine_scale must be a positive finite number"),
    (dict(refine_step=1.5), r"refine_step must be in \(0, 1\]"),
    (dict(zo_search="refine", n_global=0), "n_global must be >= 1 for zo_search=refine"),
])
def test_bad_switch_values_raise_a_named_error(values, message):
    with pytest.raises(ConfigError, match=message):
        Config.from_dict(values)


def test_zo_critic_target_scores_with_the_target_critic_only():
    nets = _nets()
    actor, critic = _params(nets, 0)
    _, other_critic = _params(nets, 1)
    for switch, changes in [("target", False), ("online", True)]:
        config = Config(algo_kwargs=dict(zo_critic=switch, n_local=8, n_global=8))
        base = _loss(config, nets, actor, critic, actor, critic)
        moved = _loss(config, nets, actor, other_critic, actor, critic)  # only the online critic changes
        assert (not np.allclose(base[0], moved[0])) == changes, switch
        assert (not np.allclose(base[1]["q"], moved[1]["q"])) == changes, switch
    # And the target critic is the one used: changing it changes a+.
    config = Config(algo_kwargs=dict(zo_critic="target", n_local=8, n_global=8))
    assert not np.allclose(_loss(config, nets, actor, critic, actor, critic)[0],
                           _loss(config, nets, actor, critic, actor, other_critic)[0])


def test_zo_center_target_samples_around_the_target_actor():
    # No global samples and a tiny local scale: a+ is within ~1e-4 of the centre, so the loss is
    # ||pi(s) - centre||^2: about 0 with the online centre, ||pi - pi'||^2 with the target one.
    nets = _nets()
    actor, critic = _params(nets, 0)
    target_actor, _ = _params(nets, 1)
    obs = jax.random.normal(jax.random.PRNGKey(100), (BATCH, OBS))
    gap = float(jnp.mean(jnp.sum((nets.actor.apply(actor, obs) - nets.actor.apply(target_actor, obs)) ** 2, -1)))
    assert gap > 1e-2
    for switch, expected in [("online", 0.0), ("target", gap)]:
        config = Config(algo_kwargs=dict(zo_center=switch, n_local=8, n_global=0, local_std=1e-5))
        loss, _ = _loss(config, nets, actor, critic, target_actor, critic)
        np.testing.assert_allclose(float(loss), expected, atol=1e-6, rtol=1e-3)


def test_zo_mask_averages_only_over_the_improving_states():
    # One global candidate: for some states it beats pi(s), for the others pi(s) stays best.
    nets = _nets()
    actor, critic = _params(nets, 0)
    obs = jax.random.normal(jax.random.PRNGKey(100), (BATCH, OBS))
    config = Config(algo_kwargs=dict(zo_mask=True, n_local=0, n_global=1))
    loss, _ = _loss(config, nets, actor, critic, actor, critic)

    first = jax.tree.map(lambda p: p[0], critic)
    score = lambda o, c: nets.critic.apply(first, jnp.broadcast_to(o[:, None], c.shape[:2] + o.shape[-1:]), c)
    current = nets.actor.apply(actor, obs)
    found = zeroth_order_search(jax.random.PRNGKey(0), obs, current, score, n_local=0, n_global=1,
                                local_std=jnp.float32(0.3), local_dist="gaussian", action_low=-1.0, action_high=1.0)
    improved = np.asarray(found.score > found.centre_score)
    assert 0 < improved.sum() < BATCH
    errors = np.sum((np.asarray(current) - np.asarray(found.action)) ** 2, -1)
    np.testing.assert_allclose(float(loss), errors[improved].mean(), rtol=1e-5)
    unmasked, _ = _loss(config.with_settings(zo_mask=False), nets, actor, critic, actor, critic)
    np.testing.assert_allclose(float(unmasked), errors.mean(), rtol=1e-5)


def test_zo_mask_with_no_improving_state_gives_zero_loss_and_gradient():
    # A critic blind to the action: every candidate ties with the centre, so no state improves.
    nets = _nets()
    actor, critic = _params(nets, 0)
    kernel = critic["params"]["MLP_0"]["Dense_0"]["kernel"]
    critic = jax.tree.map(lambda x: x, critic)
    critic["params"]["MLP_0"]["Dense_0"]["kernel"] = kernel.at[:, OBS:].set(0.0)
    config = Config(algo_kwargs=dict(zo_mask=True, zo_center="target", n_local=8, n_global=8))
    target_actor, _ = _params(nets, 1)  # centre != pi(s): unmasked, the loss would be > 0
    obs = jax.random.normal(jax.random.PRNGKey(100), (BATCH, OBS))
    fn = make_zospi_actor_loss(nets, config)
    view = LearnerView(actor, target_actor, critic, critic, None)
    (loss, _), grads = jax.value_and_grad(fn, has_aux=True)(actor, view, obs, jax.random.PRNGKey(0),
                                                            config.hyperparams())
    assert float(loss) == 0.0
    assert all(bool(jnp.all(g == 0.0)) for g in jax.tree.leaves(grads))
    loss_off, _ = make_zospi_actor_loss(nets, config.with_settings(zo_mask=False))(
        actor, view, obs, jax.random.PRNGKey(0), config.hyperparams())
    assert float(loss_off) > 1e-3


def test_global_range_and_clip_candidates_shape_the_global_box():
    key = jax.random.PRNGKey(0)
    kwargs = dict(n_local=0, n_global=4000, local_std=jnp.float32(0.1), local_dist="gaussian",
                  action_low=-1.0, action_high=1.0)
    wide = np.asarray(sample_candidates(key, jnp.zeros(2), global_range=3.0, clip_global=False, **kwargs)[1:])
    assert wide.min() < -2.9 and wide.max() > 2.9 and np.abs(wide).max() <= 3.0
    clipped = np.asarray(sample_candidates(key, jnp.zeros(2), global_range=3.0, **kwargs)[1:])
    np.testing.assert_array_equal(clipped, np.clip(wide, -1, 1))
    today = np.asarray(sample_candidates(key, jnp.zeros(2), **kwargs))
    np.testing.assert_array_equal(today, sample_candidates(key, jnp.zeros(2), global_range=1.0, clip_global=False,
                                                           **kwargs))
    assert Config(algo_kwargs=dict(global_range=0.5, global_range_per_action_dim=True)).algo_settings.global_half_width(6) == 3.0
    assert Config(algo_kwargs=dict(global_range=0.5)).algo_settings.global_half_width(6) == 0.5


def test_global_range_reaches_the_actor_loss():
    # A linear critic increasing in the (1-D) action: a+ is the largest global sample: near 1
    # in the action box, near 2 unclipped in a box of half-width 2 (global_range 2 x action
    # dimension 1), exactly 1 when the samples are clipped.
    nets = _nets(critic_hidden=(), act=1)
    actor, critic = _params(nets, 0)
    kernel = critic["params"]["MLP_0"]["Dense_0"]["kernel"]
    critic["params"]["MLP_0"]["Dense_0"]["kernel"] = kernel.at[:, OBS:].set(1.0)
    obs = jax.random.normal(jax.random.PRNGKey(100), (BATCH, OBS))
    current = np.asarray(nets.actor.apply(actor, obs))

    def loss(**switches):
        config = Config.from_dict(dict(**switches, algo_kwargs=dict(n_local=0, n_global=200)))
        view = LearnerView(actor, actor, critic, critic, None)
        return float(make_zospi_actor_loss(nets, config)(actor, view, obs, jax.random.PRNGKey(0),
                                                         config.hyperparams())[0])

    corner = lambda c: np.mean(np.sum((current - c) ** 2, -1))
    np.testing.assert_allclose(loss(), corner(1.0), rtol=0.05)
    np.testing.assert_allclose(loss(global_range=2.0, global_range_per_action_dim=True, clip_candidates=False),
                               corner(2.0), rtol=0.05)
    np.testing.assert_allclose(loss(global_range=2.0, clip_candidates=True), corner(1.0), rtol=1e-6)


# --- Algorithm 3 -------------------------------------------------------------------------------
def _quadratic(o, c):
    return -jnp.sum((c - 0.37) ** 2, axis=-1)


def test_one_refinement_step_moves_h_of_the_way_to_the_best_sample():
    obs = jnp.zeros((2, 1))
    points = jnp.array([[[-0.8], [0.9]], [[0.0], [0.5]]])
    key = jax.random.PRNGKey(3)
    out = refine_points(key, obs, points, _quadratic, steps=1, n_samples=5, scale=0.2, step_size=0.25,
                        action_low=-1.0, action_high=1.0)
    # The same draw by hand: scan splits the key into one per step.
    noise = jax.random.normal(jax.random.split(key, 1)[0], (2, 2, 5, 1))
    samples = np.clip(np.asarray(points)[:, :, None] + 0.2 * np.asarray(noise), -1, 1)
    best = np.take_along_axis(samples, np.argmax(-(samples[..., 0] - 0.37) ** 2, -1)[..., None, None], 2)[:, :, 0]
    np.testing.assert_allclose(out, np.asarray(points) + 0.25 * (best - np.asarray(points)), rtol=1e-6)


def test_refine_reaches_the_maximum_where_sample_with_the_same_candidates_does_not():
    # 64 states, pi(s) = -0.9, 4 global samples, no local ones; the objective's maximum is at
    # 0.37. sample: a+ is the best of 5 points, within 0.02 of the maximum for ~8% of states.
    # refine (20 steps of 16 samples, mu 0.1, h 0.5; 1280 more evaluations per state) climbs
    # every global sample to within ~0.01: the same candidate count, a search per candidate.
    obs = jnp.zeros((64, 1))
    current = jnp.full((64, 1), -0.9)
    kwargs = dict(n_local=0, n_global=4, local_std=jnp.float32(0.1), local_dist="gaussian",
                  action_low=-1.0, action_high=1.0)
    refine = dict(steps=20, n_samples=16, scale=0.1, step_size=0.5)
    calls = []

    def score(o, c):
        calls.append(c.shape)
        return _quadratic(o, c)

    key = jax.random.PRNGKey(0)
    sampled = zeroth_order_search(key, obs, current, score, **kwargs)
    refined = zeroth_order_search(key, obs, current, score, search="refine", refine=refine, **kwargs)
    assert calls == [(64, 5, 1)] + [(64, 4 * 16, 1)] + [(64, 5, 1)]  # one call per step (scan traces once)
    err_sample = np.abs(np.asarray(sampled.action[:, 0]) - 0.37)
    err_refine = np.abs(np.asarray(refined.action[:, 0]) - 0.37)
    assert err_refine.max() < 0.02
    assert np.mean(err_sample < 0.02) < 0.3
    assert refined.action.shape == sampled.action.shape == (64, 1)


def test_refine_works_under_vmap_of_a_population():
    obs = jnp.zeros((8, 1))
    current = jnp.zeros((8, 1))
    kwargs = dict(n_local=2, n_global=3, local_std=jnp.float32(0.1), local_dist="gaussian",
                  action_low=-1.0, action_high=1.0, search="refine",
                  refine=dict(steps=3, n_samples=4, scale=0.1, step_size=1.0))
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    batched = jax.jit(jax.vmap(lambda k: zeroth_order_search(k, obs, current, _quadratic, **kwargs).action))(keys)
    for i, k in enumerate(keys):
        np.testing.assert_allclose(batched[i], zeroth_order_search(k, obs, current, _quadratic, **kwargs).action,
                                   rtol=1e-6)


def test_every_switch_on_trains_a_vmapped_population():
    config = Config(env="probe_two_peak", total_steps=320, eval_every=160, start_steps=80, num_envs=8, batch_size=16, updates_per_step=1, eval_episodes=2, actor_hidden=(8,), critic_hidden=(8,), algo_kwargs=dict(n_local=4, n_global=4, zo_critic="target", zo_center="target", zo_mask=True, global_range=0.5, global_range_per_action_dim=True, clip_candidates=False, zo_search="refine", refine_steps=2, n_refine=3))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    state, metrics = jax.jit(jax.vmap(make_train(config), in_axes=(0, None)))(keys, config.hyperparams())
    assert metrics.eval_return.shape == (2, 2)
    assert np.all(np.isfinite(metrics.actor_loss)) and np.all(np.isfinite(metrics.critic_loss))
    assert int(state.update_steps[0]) > 0
