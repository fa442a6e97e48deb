"""The zeroth-order step: candidates in the box, the true argmax, pi(s) always a candidate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax.core.networks import Critic, apply_critics, init_critics
from zospi_jax.core.sampling import best_candidates, sample_candidates, zeroth_order_search


def zeroth_order_targets(key, obs, current, score, **kwargs):
    """(a+, its score) of ``zeroth_order_search``."""
    result = zeroth_order_search(key, obs, current, score, **kwargs)
    return result.action, result.score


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


@pytest.mark.parametrize("low,high", [(-1.0, 1.0), (2.0, 6.0)])
def test_local_samples_follow_local_std_times_the_half_range(low, high):
    # local_std is a fraction of the half-range: on [2, 6] (half-range 2) a local_std of 0.1 is a
    # Gaussian std of 0.2, or a uniform half-width of 0.2 (std 0.2 / sqrt(3)). The sample std of n
    # Gaussian draws has a standard error of about sigma / sqrt(2n) (a uniform's is smaller), so
    # 5 standard errors is the tolerance; the full range or no factor would be off by 100 of them.
    n, half = 20000, (high - low) / 2
    centre = jnp.full((1,), (low + high) / 2)  # far from the box's edges, so nothing is clipped
    for dist, expected_std in [("gaussian", 0.1 * half), ("uniform", 0.1 * half / np.sqrt(3.0))]:
        cands = sample_candidates(jax.random.PRNGKey(2), centre, n_local=n, n_global=0, local_std=jnp.float32(0.1),
                                  local_dist=dist, action_low=low, action_high=high)
        local = np.asarray(cands[1:, 0]) - float(centre[0])
        standard_error = expected_std / np.sqrt(2 * n)
        assert abs(local.std() - expected_std) < 5 * standard_error, (dist, local.std(), expected_std)
        assert abs(local.mean()) < 5 * expected_std / np.sqrt(n)
        if dist == "uniform":
            assert np.abs(local).max() <= 0.1 * half + 1e-5


def test_argmax_matches_numpy_brute_force_on_random_critics():
    obs_size, action_size, batch = 3, 2, 7
    critic = Critic((16, 16))
    key = jax.random.PRNGKey(3)
    params = init_critics(critic, key, 2, jnp.zeros(obs_size), jnp.zeros(action_size))
    obs = jax.random.normal(jax.random.PRNGKey(4), (batch, obs_size))
    current = jax.random.uniform(jax.random.PRNGKey(5), (batch, action_size), minval=-1, maxval=1)
    calls = []

    def score(o, candidates):
        calls.append((o.shape, candidates.shape))
        repeated = jnp.broadcast_to(o[:, None], candidates.shape[:2] + o.shape[-1:])
        return apply_critics(critic, params, repeated, candidates)[0]

    kwargs = dict(n_local=10, n_global=20, local_std=jnp.float32(0.3), local_dist="gaussian",
                  action_low=-1.0, action_high=1.0)
    best, best_q = zeroth_order_targets(jax.random.PRNGKey(6), obs, current, score, **kwargs)
    assert calls == [((batch, obs_size), (batch, 31, action_size))], "all candidates must be scored in ONE call"
    assert best.shape == (batch, action_size) and best_q.shape == (batch,)

    # Brute force: regenerate the same candidates and score them one by one in numpy order.
    keys = jax.random.split(jax.random.PRNGKey(6), batch)
    one = jax.jit(lambda o, a: apply_critics(critic, params, o, a)[0])  # one candidate a call
    for i in range(batch):
        cands = np.asarray(sample_candidates(keys[i], current[i], **kwargs))
        q = [float(one(obs[i], jnp.asarray(c))) for c in cands]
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


def test_bfloat16_scoring_keeps_float32_output_layer_and_picks_near_best():
    """score_dtype=bfloat16: hidden layers cast, output layer float32, a+ nearly as good as float32's."""
    from zospi_jax import Config
    from zospi_jax.core.networks import low_precision_hidden, score_candidates
    from zospi_jax.trainer import make_trainer

    config = Config(batch_size=64, actor_hidden=(32, 32), critic_hidden=(32, 32),
                    algo_kwargs=dict(n_local=20, n_global=20, score_dtype="bfloat16"))
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = trainer.init(jax.random.PRNGKey(0), hp)
    low = low_precision_hidden(state.critic_params, jnp.bfloat16)
    dtypes = {name: layer["kernel"].dtype for name, layer in low["params"]["MLP_0"].items()}
    assert dtypes == {"Dense_0": jnp.bfloat16, "Dense_1": jnp.bfloat16, "Dense_2": jnp.float32}

    obs = jax.random.uniform(jax.random.PRNGKey(1), (64, 2), minval=-1, maxval=1)
    key = jax.random.PRNGKey(2)
    losses = {}
    for dtype in ("float32", "bfloat16"):
        cfg = config.with_settings(score_dtype=dtype)
        actor_loss = trainer.algorithm.make_actor_loss(trainer.nets, cfg)
        (loss, aux), grads = jax.value_and_grad(actor_loss, has_aux=True)(
            state.actor_params, state.view(), obs, key, hp)
        best_q = aux["q"]
        assert loss.dtype == jnp.float32 and best_q.dtype == jnp.float32
        assert all(g.dtype == jnp.float32 for g in jax.tree.leaves(grads))
        losses[dtype] = (float(loss), float(best_q))
    assert abs(losses["bfloat16"][1] - losses["float32"][1]) < 1e-2 * (1 + abs(losses["float32"][1]))

    # Same key, same candidates: the candidate bf16 picks is, under the float32 critic, never
    # better than float32's argmax and within a small fraction of the candidates' spread of it.
    critic = trainer.nets.critic
    current = trainer.nets.actor.apply(state.actor_params, obs)
    kwargs = dict(n_local=20, n_global=20, local_std=hp.algo["local_std"], local_dist="gaussian",
                  action_low=-1.0, action_high=1.0)
    first = jax.tree.map(lambda p: p[:1], state.critic_params)
    q32 = lambda o, candidates: score_candidates(jnp.float32, first, o, candidates)[0]
    q16 = lambda o, candidates: score_candidates(jnp.bfloat16, first, o, candidates)[0]
    best32, _ = zeroth_order_targets(key, obs, current, q32, **kwargs)
    best16, _ = zeroth_order_targets(key, obs, current, q16, **kwargs)
    assert best16.dtype == jnp.float32
    v32 = apply_critics(critic, first, obs, best32)[0]
    v16 = apply_critics(critic, first, obs, best16)[0]
    keys = jax.random.split(key, 64)
    cands = jax.vmap(lambda k, a: sample_candidates(k, a, **kwargs))(keys, current)
    spread = jnp.std(q32(obs, cands), axis=1)
    assert bool(jnp.all(v16 <= v32 + 1e-6))
    assert bool(jnp.all(v32 - v16 <= 0.05 * spread + 1e-4))


@pytest.mark.parametrize("hidden", [(16, 16), ()])
def test_candidate_scoring_is_the_critic_on_each_state_candidate_pair(hidden):
    """score_candidates splits the first layer (state half once per state); the values must be the
    critic's own on every (state, candidate) pair, for every member, in float32 and bfloat16."""
    from zospi_jax.core.networks import low_precision_hidden, score_candidates

    critic = Critic(hidden)
    obs_size, action_size, batch, num = 5, 3, 6, 9
    params = init_critics(critic, jax.random.PRNGKey(0), 2, jnp.zeros(obs_size), jnp.zeros(action_size))
    obs = jax.random.normal(jax.random.PRNGKey(1), (batch, obs_size))
    candidates = jax.random.uniform(jax.random.PRNGKey(2), (batch, num, action_size), minval=-1, maxval=1)
    repeated = jnp.repeat(obs[:, None], num, axis=1)
    expected = apply_critics(critic, params, repeated, candidates)
    q = score_candidates(jnp.float32, params, obs, candidates)
    assert q.shape == (2, batch, num) and q.dtype == jnp.float32
    np.testing.assert_allclose(q, expected, rtol=1e-5, atol=1e-5)
    assert not np.allclose(q[0], q[1])  # members stay apart

    low = low_precision_hidden(params, jnp.bfloat16)
    expected16 = apply_critics(critic, low, repeated.astype(jnp.bfloat16), candidates.astype(jnp.bfloat16))
    q16 = score_candidates(jnp.bfloat16, params, obs, candidates)
    assert q16.dtype == jnp.float32
    np.testing.assert_allclose(q16, expected16.astype(jnp.float32), rtol=0.02, atol=0.02)
    with pytest.raises(ValueError, match="not a Critic"):
        score_candidates(jnp.float32, {"params": {"Dense_0": {"kernel": jnp.zeros((2, 8, 1))}}}, obs, candidates)
