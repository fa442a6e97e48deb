"""SAC (zospi_jax/algos/sac.py): its maths against hand computation on a fixed batch, its
settings, its saved policy, and learning on a probe and on Pendulum.

The squashed Gaussian's log-density is checked against distrax's ``Transformed(Normal, Tanh)``,
an independent implementation of the same change of variables.
"""

import math

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from zospi_jax import Config, ConfigError, train
from zospi_jax.algos import LearnerView, Networks, Transition, get_algorithm, make_critic_loss
from zospi_jax.algos.sac import SquashedGaussianActor, make_temperature
from zospi_jax.core.networks import Critic, apply_critics, init_critics

OBS, ACT, B = 3, 2, 16


def _setup(low=-1.0, high=1.0, **kwargs):
    config = Config(algo="sac", actor_hidden=(16,), critic_hidden=(16,), algo_kwargs=kwargs)
    algorithm = get_algorithm("sac")
    actor = algorithm.make_actor(config, ACT, low, high)
    nets = Networks(actor, Critic((16,)), low, high)
    k_a, k_c, k_t = jax.random.split(jax.random.PRNGKey(0), 3)
    actor_params = actor.init(k_a, jnp.zeros(OBS))
    critics = init_critics(nets.critic, k_c, 2, jnp.zeros(OBS), jnp.zeros(ACT))
    targets = init_critics(nets.critic, k_t, 2, jnp.zeros(OBS), jnp.zeros(ACT))
    extra = make_temperature(nets, config).init(jax.random.PRNGKey(1))
    return config, algorithm, nets, actor_params, critics, targets, extra


def _by_hand_sample(nets, params, obs, key):
    """a = low + half * (tanh(u) + 1), u = mean + std * eps; log pi(a) = sum log N(u) - log(1 - tanh(u)^2)
    - log(half), written out directly (no stable forms)."""
    mean, log_std = nets.actor.apply(params, obs, method=SquashedGaussianActor.distribution)
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    log_normal = -0.5 * ((u - mean) / std) ** 2 - jnp.log(std) - 0.5 * jnp.log(2 * jnp.pi)
    half = (nets.action_high - nets.action_low) / 2
    log_prob = jnp.sum(log_normal - jnp.log(1 - jnp.tanh(u) ** 2) - jnp.log(half), axis=-1)
    return nets.action_low + half * (jnp.tanh(u) + 1), log_prob


def test_log_prob_matches_distrax_tanh_transformed_normal():
    _, _, nets, params, *_ = _setup()
    obs = jax.random.normal(jax.random.PRNGKey(2), (B, OBS))
    action, log_prob = nets.actor.apply(params, obs, jax.random.PRNGKey(3), method=SquashedGaussianActor.sample)
    mean, log_std = nets.actor.apply(params, obs, method=SquashedGaussianActor.distribution)
    dist = distrax.Transformed(distrax.MultivariateNormalDiag(mean, jnp.exp(log_std)), distrax.Block(distrax.Tanh(), 1))
    np.testing.assert_allclose(log_prob, dist.log_prob(action), rtol=1e-4, atol=1e-4)
    assert float(jnp.max(jnp.abs(action))) < 1.0


def test_box_scaling_enters_the_log_prob_and_the_greedy_action():
    _, _, nets, params, *_ = _setup(low=0.0, high=4.0)  # half-range 2: log pi drops by A * log 2
    obs = jax.random.normal(jax.random.PRNGKey(2), (B, OBS))
    key = jax.random.PRNGKey(3)
    action, log_prob = nets.actor.apply(params, obs, key, method=SquashedGaussianActor.sample)
    by_hand_action, by_hand = _by_hand_sample(nets, params, obs, key)
    np.testing.assert_allclose(action, by_hand_action, rtol=1e-5)
    np.testing.assert_allclose(log_prob, by_hand, rtol=1e-4, atol=1e-4)
    mean, _ = nets.actor.apply(params, obs, method=SquashedGaussianActor.distribution)
    np.testing.assert_allclose(nets.actor.apply(params, obs), 2.0 * (jnp.tanh(mean) + 1.0), rtol=1e-6)
    assert float(jnp.min(action)) > 0.0 and float(jnp.max(action)) < 4.0


def _batch():
    k = jax.random.split(jax.random.PRNGKey(4), 4)
    return Transition(obs=jax.random.normal(k[0], (B, OBS)), action=jax.random.uniform(k[1], (B, ACT), minval=-1),
                      reward=jax.random.normal(k[2], (B,)), next_obs=jax.random.normal(k[3], (B, OBS)),
                      terminated=jnp.zeros(B).at[0].set(1.0))


@pytest.mark.parametrize("autotune", [True, False])
def test_critic_loss_is_the_soft_bellman_error(autotune):
    config, algorithm, nets, actor, critics, targets, extra = _setup(autotune=autotune, alpha=0.3, init_alpha=0.5)
    hp, batch, key = config.hyperparams(), _batch(), jax.random.PRNGKey(5)
    view = LearnerView(actor, actor, critics, targets, extra)
    loss, _ = make_critic_loss(nets, algorithm.make_next_value(nets, config))(critics, view, batch, key, hp)
    # y = r + gamma (1 - d) (min_k Q'_k(s', a') - alpha log pi(a'|s')), a' ~ pi(s') of the ONLINE actor.
    alpha = 0.5 if autotune else 0.3
    next_action, next_log_prob = _by_hand_sample(nets, actor, batch.next_obs, key)
    next_q = jnp.min(apply_critics(nets.critic, targets, batch.next_obs, next_action), axis=0)
    y = batch.reward + 0.99 * (1 - batch.terminated) * (next_q - alpha * next_log_prob)
    q = apply_critics(nets.critic, critics, batch.obs, batch.action)
    assert float(loss) == pytest.approx(float(jnp.sum(jnp.mean((q - y) ** 2, axis=1))), rel=1e-4)


def test_actor_loss_and_temperature_step_by_hand():
    config, algorithm, nets, actor, critics, targets, extra = _setup(init_alpha=0.5, alpha_lr=0.01)
    hp, obs, key = config.hyperparams(), _batch().obs, jax.random.PRNGKey(6)
    view = LearnerView(actor, actor, critics, targets, extra)
    loss, aux = algorithm.make_actor_loss(nets, config)(actor, view, obs, key, hp)
    action, log_prob = _by_hand_sample(nets, actor, obs, key)
    q = jnp.min(apply_critics(nets.critic, critics, obs, action), axis=0)  # the online critics
    assert float(loss) == pytest.approx(float(jnp.mean(0.5 * log_prob - q)), rel=1e-4)
    assert float(aux["log_prob"]) == pytest.approx(float(jnp.mean(log_prob)), rel=1e-4)

    # Temperature: one Adam step on -log_alpha * (mean log pi + target entropy), target = -|A|.
    new = make_temperature(nets, config).update(extra, aux, hp)
    alpha_loss = lambda la: -la * (jnp.mean(log_prob) + (-1.0 * ACT))  # noqa: E731
    opt = optax.adam(0.01)
    updates, _ = opt.update(jax.grad(alpha_loss)(extra["log_alpha"]), opt.init(extra["log_alpha"]))
    assert float(new["log_alpha"]) == pytest.approx(float(math.log(0.5) + updates), rel=1e-5)
    # Entropy above the target (log pi below -target) pushes alpha down, and the other way round.
    direction = np.sign(float(new["log_alpha"]) - math.log(0.5))
    assert direction == -np.sign(float(-jnp.mean(log_prob)) - (-1.0 * ACT))


def test_a_fixed_temperature_stays_where_it_was_set():
    # A tuned one moves: tests/test_diagnostics.py follows its alpha column down from 1.
    base = dict(env="probe_constant", total_steps=1200, eval_every=400, start_steps=400, num_envs=4, batch_size=32,
                eval_episodes=2, actor_hidden=(8,), critic_hidden=(8,))
    fixed = train(Config.from_dict(dict(algo="sac", algo_kwargs={"autotune": False, "init_alpha": 0.7}, **base)), progress=False)
    assert float(fixed.state.extra["log_alpha"]) == pytest.approx(math.log(0.7))


@pytest.mark.parametrize("kwargs,message", [
    ({"alpha": -1.0}, "setting alpha must be a positive finite number"),
    ({"autotune": 1}, "setting autotune must be true or false"),
    ({"tempreature": 1.0}, "algo sac has no setting 'tempreature'; its settings: autotune, alpha"),
])
def test_bad_sac_settings_are_refused_before_anything_compiles(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        Config(algo="sac", algo_kwargs=kwargs)
    with pytest.raises(ConfigError, match="algo td3 has no setting .not_a_setting.; its settings: target_noise, target_noise_clip, actor_every, target_every"):
        Config(algo="td3", algo_kwargs={"not_a_setting": 0.1})
    with pytest.raises(ConfigError, match=r"algo td3 does not declare alpha: a setting of sac \(td3's own: target_noise, target_noise_clip, actor_every"):
        Config(algo="td3", algo_kwargs={"alpha": 0.1})  # sac's own: an error for td3, naming whose it is


def test_sac_learns_the_soft_value_of_the_constant_probe_and_its_saved_policy_acts_greedily(tmp_path):
    # probe_constant: r = 1, gamma = 0.9, time limit 10, bootstrapped through the truncation. For a
    # policy that is the same in every state the soft Q is (1 + gamma * alpha * H) / (1 - gamma),
    # H = E[-log pi]: 13.9 at the run's final alpha (0.63) and entropy (0.68), measured 14.06 (seed
    # 0). Without the entropy term it would be 10; with a time limit taken as termination, about 4-6.
    from zospi_jax.storage.policy import read_policy

    config = Config(algo="sac", env="probe_constant", gamma=0.9, tau=0.05, num_envs=8, total_steps=4000,
                    eval_every=1000, start_steps=1000, batch_size=64, updates_per_step=4, eval_episodes=4,
                    actor_hidden=(32, 32), critic_hidden=(64, 64))
    result = train(config, run_dir=tmp_path / "run", progress=False)
    alpha = math.exp(float(result.state.extra["log_alpha"]))
    actor = get_algorithm("sac").make_actor(config, 1, -1.0, 1.0)
    _, log_prob = actor.apply(result.state.actor_params, jnp.ones((4096, 1)), jax.random.PRNGKey(0),
                              method=SquashedGaussianActor.sample)
    expected = (1.0 + 0.9 * alpha * -float(jnp.mean(log_prob))) / 0.1
    q = apply_critics(Critic((64, 64)), result.state.critic_params, jnp.ones(1), jnp.zeros(1))
    np.testing.assert_allclose(np.asarray(q), expected, atol=1.0)

    policy = read_policy(tmp_path / "run")
    obs = jnp.linspace(-1, 1, 4)[:, None]
    mean, _ = actor.apply(result.state.actor_params, obs, method=SquashedGaussianActor.distribution)
    np.testing.assert_allclose(policy.act_fn()(obs), jnp.tanh(mean), rtol=1e-5)


def test_sac_climbs_the_single_peak_probe():
    # probe_quadratic: reward 1 - (a - 0.5)^2. Seed 0: 0.517 before any update (1000 steps), 0.986
    # at 4000 (seed 1: 0.987); the entropy bonus keeps the greedy action a little off the peak.
    probe = dict(env="probe_quadratic", num_envs=8, total_steps=4000, eval_every=1000, start_steps=1000,
                 batch_size=64, updates_per_step=4, eval_episodes=4, actor_hidden=(32, 32), critic_hidden=(32, 32))
    returns = np.asarray(train(Config.from_dict(dict(algo="sac", **probe)), progress=False).metrics["eval_return"])
    assert returns[0] < 0.6 and returns[-1] > 0.97
