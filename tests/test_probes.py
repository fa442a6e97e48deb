"""The one-step bandits' reward functions, their known optima and success thresholds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.envs import PROBE_ENVS, make_env
from zospi_jax.envs.probes import OneStepBandit, multi_peak_6d_reward, narrow_far_reward


def _ascend(f, a, steps=3000, lr=0.01):
    grad = jax.jit(jax.grad(f))
    for _ in range(steps):
        a = jnp.clip(a + lr * grad(a), -1.0, 1.0)
    return a


def test_narrow_far_reward_by_hand():
    # 0.5 exp(-((a + 0.5) / 0.5)^2) + exp(-((a - 0.9) / 0.05)^2)
    np.testing.assert_allclose(narrow_far_reward(jnp.array([0.9])), 1.0 + 0.5 * np.exp(-(1.4 / 0.5) ** 2), rtol=1e-6)
    np.testing.assert_allclose(narrow_far_reward(jnp.array([-0.5])), 0.5 + np.exp(-(1.4 / 0.05) ** 2), rtol=1e-6)
    np.testing.assert_allclose(narrow_far_reward(jnp.array([0.95])), np.exp(-1.0) + 0.5 * np.exp(-2.9 ** 2),
                               rtol=1e-6)


def test_multi_peak_6d_reward_by_hand():
    top = jnp.array([0.7, -0.7, 0.7, -0.7, 0.7, -0.7])
    # The global peak, plus the wide low peak's tail: d^2 = 3 * 1.0^2 + 3 * 0.4^2 = 3.48.
    np.testing.assert_allclose(multi_peak_6d_reward(top), 1.0 + 0.5 * np.exp(-3.48), rtol=1e-5)
    np.testing.assert_allclose(multi_peak_6d_reward(jnp.full(6, -0.3)), 0.5, atol=1e-3)


@pytest.mark.parametrize("name,start,local", [("two_peak", 0.0, -0.5), ("narrow_far", 0.0, -0.5),
                                              ("multi_peak_6d", 0.0, -0.3)])
def test_known_optimum_and_gradient_from_the_initial_action_climbs_a_local_peak(name, start, local):
    bandit = OneStepBandit(name)
    best = bandit.optimum
    size = best.shape[0]
    # The optimum: gradient ascent started there stays (within the other peaks' tails), and no
    # random action beats it.
    np.testing.assert_allclose(_ascend(bandit.reward_fn, best, steps=2000, lr=1e-3), best, atol=0.01)  # lr below 2 / curvature
    x = jax.random.uniform(jax.random.PRNGKey(0), (100_000, size), minval=-1, maxval=1)
    assert float(jnp.max(jax.vmap(bandit.reward_fn)(x))) <= float(bandit.reward_fn(best)) + 1e-5
    # From the initial policy's action (about 0) the gradient climbs the low peak.
    end = _ascend(bandit.reward_fn, jnp.full(size, start + 1e-3))
    np.testing.assert_allclose(end, jnp.full(size, local), atol=0.02)
    assert float(bandit.reward_fn(end)) < 0.55


@pytest.mark.parametrize("name,tol", [("two_peak", 0.05), ("narrow_far", 0.025), ("multi_peak_6d", 0.15)])
def test_success_return_separates_the_optimum_from_every_other_peak(name, tol):
    bandit = OneStepBandit(name)
    threshold = bandit.success_return(tol)
    assert 0.75 < threshold < float(bandit.reward_fn(bandit.optimum))
    size = bandit.optimum.shape[0]
    x = jax.random.uniform(jax.random.PRNGKey(1), (200_000, size), minval=-1, maxval=1)
    x = jnp.concatenate([x, bandit.optimum + tol * 1.1 * jax.random.normal(jax.random.PRNGKey(2), (20_000, size))])
    success = jax.vmap(bandit.reward_fn)(x) >= threshold
    dist = jnp.linalg.norm(x - bandit.optimum, axis=1)
    # Above the threshold only near the tolerance ball: the other peaks' tails tilt the global
    # peak a little (1-D: 1% of tol; 6-D: the wide peak's tail stretches the set to 1.09 tol
    # towards it), and the whole ball is inside (the threshold is the ball's lowest reward).
    slack = 1.01 if size == 1 else 1.1
    assert float(jnp.max(jnp.where(success, dist, 0.0))) <= tol * slack
    assert int(jnp.sum(success)) > 0


def test_new_probes_are_registered():
    for name, size in [("probe_narrow_far", 1), ("probe_multi_peak_6d", 6)]:
        assert name in PROBE_ENVS
        info = make_env(name)
        assert info.raw.action_size == size and info.episode_length == 1
        state = info.env.step(info.env.reset(jax.random.PRNGKey(0)), info.raw.optimum)
        assert float(state.reward) > 0.99 and float(state.done) == 1.0


def test_probe_script_statistics():
    from experiments.probes import stay_step, wilson

    steps = np.array([500, 1000, 1500, 2000])
    assert stay_step(steps, np.array([False, True, False, True])) == 2000
    assert stay_step(steps, np.array([True, True, True, True])) == 500
    assert stay_step(steps, np.array([True, True, True, False])) == float("inf")
    low, high = wilson(9, 16)  # (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), z = 1.96
    np.testing.assert_allclose([low, high], [0.3318, 0.7690], atol=1e-3)
    assert wilson(0, 16)[0] == 0.0 and abs(wilson(0, 16)[1] - 0.1936) < 1e-3


def test_a_probe_observes_the_constant_one_as_documented():
    import jax

    from zospi_jax.envs import make_env

    for name in ("probe_two_peak", "probe_quadratic", "probe_multi_peak_6d"):
        env = make_env(name).env
        state = env.reset(jax.random.PRNGKey(3))
        stepped = env.step(state, jax.numpy.zeros((env.action_size,)))
        assert state.obs.tolist() == [1.0] and stepped.obs.tolist() == [1.0], name
