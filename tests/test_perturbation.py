"""The authors' perturbation network (zospi's perturb_phi; zospi_jax/algos/zospi.py): its bound,
its loss and the perturbed a+ against hand computation on a fixed batch, phi = 0 as today's
ZOSPI, and a short run acting, evaluating and saving through it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config, ConfigError, train
from zospi_jax.algos import LearnerView, Networks, get_algorithm
from zospi_jax.algos.zospi import PerturbedActor
from zospi_jax.core.networks import MLP, Actor, Critic, apply_critics, init_critics
from zospi_jax.core.sampling import global_samples, zeroth_order_search

OBS, ACT, B = 3, 2, 16


def _setup(phi=0.05, low=-1.0, high=1.0, **config_changes):
    config = Config.from_dict(dict(actor_hidden=(16,), critic_hidden=(16,), n_local=4, n_global=6,
                                   algo_kwargs={"perturb_phi": phi, "perturb_samples": 5}, **config_changes))
    actor = get_algorithm("zospi").make_actor(config, ACT, low, high)
    nets = Networks(actor, Critic((16,)), low, high)
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    params, target = actor.init(k[0], jnp.zeros(OBS)), actor.init(k[1], jnp.zeros(OBS))
    critics = init_critics(nets.critic, k[2], 2, jnp.zeros(OBS), jnp.zeros(ACT))
    obs = jax.random.normal(k[3], (B, OBS))
    return config, nets, params, target, critics, obs


def _xi_by_hand(params, obs, actions, phi, low=-1.0, high=1.0, hidden=(400, 300)):
    """clip(a + phi * half * tanh(MLP_400,300([s, a])), box), written out from the parameters."""
    residual = MLP(hidden, ACT).apply({"params": params["params"]["perturb"]},
                                              jnp.concatenate([obs, actions], axis=-1))
    return jnp.clip(actions + phi * (high - low) / 2 * jnp.tanh(residual), low, high)


def test_the_residual_stays_within_phi_of_the_action_and_inside_the_box():
    _, nets, params, _, _, obs = _setup(phi=0.05, low=-2.0, high=2.0)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (B, 7, ACT), minval=-3.0, maxval=3.0)  # some outside
    out = nets.actor.apply(params, jnp.broadcast_to(obs[:, None], (B, 7, OBS)), actions, method=PerturbedActor.perturb)
    inside = jnp.clip(actions, -2.0, 2.0)
    assert float(jnp.max(jnp.abs(out - inside))) <= 0.05 * 2.0 + 1e-6
    assert float(jnp.max(jnp.abs(out))) <= 2.0
    assert float(jnp.max(jnp.abs(out - inside))) > 0.01  # it does move the actions
    np.testing.assert_allclose(out, _xi_by_hand(params, jnp.broadcast_to(obs[:, None], (B, 7, OBS)), actions, 0.05,
                                                -2.0, 2.0), rtol=1e-5, atol=1e-6)
    # The agent acts with xi(s, pi(s)), pi(s) the plain actor on the same MLP_0 parameters.
    base = Actor((16,), ACT, -2.0, 2.0).apply({"params": {"MLP_0": params["params"]["MLP_0"]}}, obs)
    np.testing.assert_allclose(nets.actor.apply(params, obs), _xi_by_hand(params, obs, base, 0.05, -2.0, 2.0),
                               rtol=1e-5, atol=1e-6)


def test_perturb_hidden_sets_the_residual_widths_and_bad_text_is_one_clear_error():
    config = Config(actor_hidden=(16,), critic_hidden=(16,), algo_kwargs={"perturb_phi": 0.1, "perturb_hidden": "8x4"})
    actor = get_algorithm("zospi").make_actor(config, ACT, -1.0, 1.0)
    params = actor.init(jax.random.PRNGKey(0), jnp.zeros(OBS))
    kernels = [params["params"]["perturb"][f"Dense_{i}"]["kernel"].shape for i in range(3)]
    assert kernels == [(OBS + ACT, 8), (8, 4), (4, ACT)]
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    actions = jax.random.uniform(jax.random.PRNGKey(2), (B, ACT), minval=-1, maxval=1)
    np.testing.assert_allclose(actor.apply(params, obs, actions, method=PerturbedActor.perturb),
                               _xi_by_hand(params, obs, actions, 0.1, hidden=(8, 4)), rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="perturb_hidden must be positive widths joined by x"):
        Config(algo_kwargs={"perturb_phi": 0.1, "perturb_hidden": "8,4"})
    # One width reads as a number on the command line (perturb_hidden=64): still the text "64".
    assert Config(algo_kwargs=["perturb_phi=0.1", "perturb_hidden=64"]).algo_settings.perturb_layers == (64,)


def test_actor_loss_is_the_regression_onto_the_perturbed_winner_plus_the_perturbation_loss():
    config, nets, params, target, critics, obs = _setup(zo_center="target", zo_critic="target")
    view = LearnerView(params, target, critics, critics, None)
    key, hp = jax.random.PRNGKey(3), config.hyperparams()
    loss, aux = get_algorithm("zospi").make_actor_loss(nets, config)(params, view, obs, key, hp)

    def base(p, o):
        return nets.actor.apply(p, o, method=PerturbedActor.base)

    first = jax.tree.map(lambda p: p[0], critics)
    score = lambda o, c: nets.critic.apply(first, jnp.broadcast_to(o[:, None], c.shape[:2] + o.shape[-1:]), c)  # noqa: E731
    found = zeroth_order_search(key, obs, base(target, obs), score, n_local=4, n_global=6, local_std=hp.algo["local_std"],
                                local_dist="gaussian", action_low=-1.0, action_high=1.0,
                                transform=lambda o, c: _xi_by_hand(
                                    target, jnp.broadcast_to(o[:, None], c.shape[:2] + o.shape[-1:]), c, 0.05))
    regression = jnp.mean(jnp.sum((base(params, obs) - found.action) ** 2, axis=-1))
    samples = global_samples(jax.random.fold_in(key, 1), B * 5, ACT, -1.0, 1.0).reshape(B, 5, ACT)
    wide_obs = jnp.broadcast_to(obs[:, None], (B, 5, OBS))
    perturb_loss = -jnp.mean(nets.critic.apply(first, wide_obs, _xi_by_hand(params, wide_obs, samples, 0.05)))
    assert float(aux["perturb_loss"]) == pytest.approx(float(perturb_loss), rel=1e-5)
    assert float(loss) == pytest.approx(float(regression + perturb_loss), rel=1e-5)

    # Each part trains its own network: the perturbation loss moves only xi, the regression only pi.
    grads = jax.grad(lambda p: get_algorithm("zospi").make_actor_loss(nets, config)(p, view, obs, key, hp)[0])(params)
    xi_only = jax.grad(lambda p: -jnp.mean(nets.critic.apply(
        first, wide_obs, nets.actor.apply(p, wide_obs, samples, method=PerturbedActor.perturb))))(params)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-7),
                 grads["params"]["perturb"], xi_only["params"]["perturb"])
    assert all(float(jnp.max(jnp.abs(g))) == 0.0 for g in jax.tree.leaves(xi_only["params"]["MLP_0"]))


def test_the_critic_target_uses_the_target_actor_without_the_perturbation():
    config, nets, params, target, critics, obs = _setup()
    view = LearnerView(params, target, critics, critics, None)
    key, hp = jax.random.PRNGKey(4), config.hyperparams()
    value = get_algorithm("zospi").make_next_value(nets, config)(view, obs, key, hp)
    next_action = nets.actor.apply(target, obs, method=PerturbedActor.base)
    noise = jnp.clip(0.2 * jax.random.normal(key, next_action.shape), -0.5, 0.5)
    by_hand = jnp.min(apply_critics(nets.critic, critics, obs, jnp.clip(next_action + noise, -1, 1)), axis=0)
    np.testing.assert_allclose(value, by_hand, rtol=1e-5)


SMALL = dict(total_steps=1200, eval_every=400, start_steps=400, num_envs=4, batch_size=16, eval_episodes=2,
             env_kwargs={"size": 8}, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2)


def test_phi_zero_is_todays_zospi_bit_for_bit():
    plain = train(Config.from_dict(SMALL), progress=False)
    off = train(Config.from_dict(dict(algo_kwargs={"perturb_phi": 0.0}, **SMALL)), progress=False)
    np.testing.assert_array_equal(np.asarray(plain.metrics["eval_return"]), np.asarray(off.metrics["eval_return"]))
    jax.tree.map(np.testing.assert_array_equal, plain.state.actor_params, off.state.actor_params)
    assert set(plain.state.actor_params["params"]) == {"MLP_0"}


def test_a_run_with_the_perturbation_network_acts_and_saves_through_it(tmp_path):
    from zospi_jax.storage.policy import read_policy

    # A small perturbation network (the authors' is 400x300 with 50 samples: 0.6 GFLOP an update);
    # the widths are the setting's own test's.
    config = Config.from_dict(dict(algo_kwargs={"perturb_phi": 0.05, "perturb_hidden": "8x8", "perturb_samples": 5},
                                   **SMALL))
    result = train(config, run_dir=tmp_path / "run", progress=False)
    params = result.state.actor_params
    assert set(params["params"]) == {"MLP_0", "perturb"} and np.all(np.isfinite(result.metrics["eval_return"]))
    start = jax.tree.map(lambda p: p, get_algorithm("zospi").make_actor(config, 2, -1.0, 1.0).init(
        jax.random.PRNGKey(0), jnp.zeros(2)))
    assert not np.allclose(params["params"]["perturb"]["Dense_2"]["kernel"], start["params"]["perturb"]["Dense_2"]["kernel"])
    obs = jnp.linspace(-1, 1, 8).reshape(4, 2)
    saved = read_policy(tmp_path / "run")
    np.testing.assert_allclose(saved.act_fn()(obs), get_algorithm("zospi").make_actor(config, 2, -1.0, 1.0).apply(
        params, obs), rtol=1e-6)


def test_the_authors_preset_turns_it_on_and_bad_values_are_refused():
    assert Config.from_preset("authors").algo_settings.perturb_phi == 0.05
    with pytest.raises(ConfigError, match=r"setting perturb_phi must be in \[0, 1\]"):
        Config(algo_kwargs={"perturb_phi": -0.1})
    # zospi_ucb has no perturbation network: zospi's setting is refused naming zospi, and so is a name
    # nobody declares.
    with pytest.raises(ConfigError, match="algo zospi_ucb does not declare perturb_phi: a setting of zospi "):
        Config(algo="zospi_ucb", algo_kwargs={"perturb_phi": 0.05})
    with pytest.raises(ConfigError, match="algo zospi has no setting 'perturb_ph'"):
        Config(algo_kwargs={"perturb_ph": 0.05})
