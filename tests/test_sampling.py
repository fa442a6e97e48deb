"""The zeroth-order step: candidates in the box, the true argmax, pi(s) always a candidate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.networks import Critic, apply_critics, init_critics
from zospi_jax.sampling import best_candidates, sample_candidates, zeroth_order_targets


@pytest.mark.parametrize("dist", ["gaussian", "uniform"])
@pytest.mark.parametrize("low,high", [(-1.0, 1.0), (0.0, 5.0), (-0.2, -0.1), (-30.0, 2.0)])
def test_candidates_inside_the_box_and_current_action_first(dist, low, high):
    key = jax.random.PRNGKey(1)
    current = jnp.array([low, (low + high) / 2, high])
    cands = sample_candidates(key, current, n_local=40, n_global=60, local_std=jnp.float32(2.0),
                              local_dist=dist, action_low=low, action_high=high)
    assert cands.shape == (101, 3)
    assert bool(jnp.all(cands >= low)) and bool(jnp.all(cands <= high))
    np.testing.assert_array_equal(cands[0], current)
    # Global samples spread over the whole box (not just around pi(s)).
    global_part = np.asarray(cands[41:])
    assert global_part.min() < low + 0.2 * (high - low) and global_part.max() > high - 0.2 * (high - low)


def test_local_samples_follow_local_std():
    key = jax.random.PRNGKey(2)
    current = jnp.zeros((1,))
    for dist, expected_std in [("gaussian", 0.1), ("uniform", 0.1 / np.sqrt(3.0))]:
        cands = sample_candidates(key, current, n_local=20000, n_global=0, local_std=jnp.float32(0.1),
                                  local_dist=dist, action_low=-1.0, action_high=1.0)
        local = np.asarray(cands[1:, 0])
        assert abs(local.std() - expected_std) < 0.01 * 3
        if dist == "uniform":
            assert np.abs(local).max() <= 0.1 + 1e-6


def test_argmax_matches_numpy_brute_force_on_random_critics():
    obs_size, action_size, batch = 3, 2, 7
    critic = Critic((16, 16))
    key = jax.random.PRNGKey(3)
    params = init_critics(critic, key, 2, jnp.zeros(obs_size), jnp.zeros(action_size))
    obs = jax.random.normal(jax.random.PRNGKey(4), (batch, obs_size))
    current = jax.random.uniform(jax.random.PRNGKey(5), (batch, action_size), minval=-1, maxval=1)
    calls = []

    def score(o, a):
        calls.append(o.shape)
        return apply_critics(critic, params, o, a)[0]

    kwargs = dict(n_local=10, n_global=20, local_std=jnp.float32(0.3), local_dist="gaussian",
                  action_low=-1.0, action_high=1.0)
    best, best_q = zeroth_order_targets(jax.random.PRNGKey(6), obs, current, score, **kwargs)
    assert calls == [(batch * 31, obs_size)], "all candidates must be scored in ONE batched call"
    assert best.shape == (batch, action_size) and best_q.shape == (batch,)

    # Brute force: regenerate the same candidates and score them one by one in numpy order.
    keys = jax.random.split(jax.random.PRNGKey(6), batch)
    for i in range(batch):
        cands = np.asarray(sample_candidates(keys[i], current[i], **kwargs))
        q = [float(apply_critics(critic, params, obs[i], jnp.asarray(c))[0]) for c in cands]
        j = int(np.argmax(q))
        np.testing.assert_allclose(np.asarray(best[i]), cands[j], rtol=0, atol=0)
        np.testing.assert_allclose(float(best_q[i]), q[j], rtol=1e-5)
        # pi(s) is a candidate, so the chosen action is never worse than it.
        assert float(best_q[i]) >= q[0] - 1e-6


def test_best_candidates_shapes_and_gradient_stopped():
    cands = jnp.arange(2 * 4 * 3, dtype=jnp.float32).reshape(2, 4, 3)
    scores = jnp.array([[0.0, 3.0, 1.0, 2.0], [5.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(best_candidates(cands, scores), np.stack([cands[0, 1], cands[1, 0]]))

    def loss(a):
        best, _ = zeroth_order_targets(jax.random.PRNGKey(0), jnp.zeros((2, 1)), a, lambda o, x: -jnp.sum(x**2, -1),
                                       n_local=3, n_global=3, local_std=jnp.float32(0.1), local_dist="uniform",
                                       action_low=-1.0, action_high=1.0)
        return jnp.sum(best)

    np.testing.assert_array_equal(jax.grad(loss)(jnp.full((2, 2), 0.5)), np.zeros((2, 2)))
