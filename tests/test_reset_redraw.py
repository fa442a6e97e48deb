"""The reset pool's two redraw schedules (``Config.reset_redraw``): "cond" (a ``lax.cond`` on the
global counter in every iteration) and "blocked" (nested scans, an unconditional redraw after
each block of ``reset_refresh`` iterations) give the same run from an aligned start."""

import jax
import numpy as np
from jax.tree_util import keystr, tree_flatten_with_path

from zospi_jax import Config
from zospi_jax.training import make_train, make_trainer, trainer_population_axes

# Maze episodes of 4 steps (finished envs take pool states at iterations 3 and 7), learning from
# the third iteration on (env_steps > start_steps), a redraw every 4 iterations.
TINY = dict(env_kwargs={"size": 2}, num_envs=3, eval_every=24, total_steps=240, buffer_size=256, start_steps=6,
            batch_size=4, updates_per_step=1, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,), n_local=1,
            n_global=1, reset_refresh=4)


def _trainers(**changes):
    return {mode: make_trainer(Config(reset_redraw=mode, **TINY, **changes)) for mode in ("cond", "blocked")}


def _assert_same(cond, blocked):
    # Keys, counters, the pool, env states and every int leaf are equal bit for bit; float leaves
    # of the learning path are compared at 1e-6: XLA fuses the two differently nested programs
    # differently, and on the CPU some Adam moments and replayed actions came out one float32 ulp
    # apart (at most 1.2e-7 absolute).
    cond_leaves, blocked_leaves = tree_flatten_with_path(cond)[0], jax.tree.leaves(blocked)
    assert len(cond_leaves) == len(blocked_leaves)
    for (path, a), b in zip(cond_leaves, blocked_leaves):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, keystr(path)
        exact = not np.issubdtype(a.dtype, np.floating) or any(
            name in keystr(path) for name in (".reset_pool", ".env_state", ".key"))
        if exact:
            np.testing.assert_array_equal(a, b, err_msg=keystr(path))
        else:
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6, err_msg=keystr(path))


def test_blocked_redraw_equals_the_cond_schedule_from_an_aligned_start():
    trainers = _trainers()
    hp = trainers["cond"].config.hyperparams()
    start = trainers["cond"].init(jax.random.PRNGKey(0), hp)
    for length in (8, 10):  # two whole blocks; two blocks and a remainder run the cond way
        cond, blocked = (jax.jit(lambda s, t=trainers[m]: t.iterate(s, hp, length))(start) for m in ("cond", "blocked"))
        _assert_same(cond, blocked)  # the final TrainState and the per-iteration outputs
        state, (losses, learned, _, finished) = blocked
        assert losses.shape == (length, 3) and int(state.env_steps) == 3 * length
        assert learned[-1] == 1.0 and np.any(losses[-1] != 0.0)  # the learning path ran
        assert np.sum(finished) > 0  # envs restarted from the pool
        assert not np.array_equal(state.reset_pool.obs, start.reset_pool.obs)  # and it was redrawn


def test_blocked_redraw_from_a_misaligned_start_redraws_at_its_own_block_ends():
    trainers = _trainers()
    blocked = trainers["blocked"]
    hp = blocked.config.hyperparams()
    start = blocked.init(jax.random.PRNGKey(1), hp)
    first, _ = jax.jit(lambda s: blocked.iterate(s, hp, 3))(start)  # shorter than a block: the cond way
    np.testing.assert_array_equal(first.reset_pool.obs, start.reset_pool.obs)  # no redraw before iteration 3
    state, (_, _, _, finished) = jax.jit(lambda s: blocked.iterate(s, hp, 8))(first)  # iterations 3..10
    # Blocks 3..6 and 7..10: the last redraw used the reset key of iteration 10 (as iteration()
    # splits it: key, k_act, k_reset, k_update = split(state.key, 4); no bootstrap masks here).
    key = first.key
    for _ in range(7):
        key = jax.random.split(key, 4)[0]
    expected = blocked.redraw_pool(jax.random.split(key, 4)[2], first.reset_pool)
    for a, b in zip(jax.tree.leaves(state.reset_pool), jax.tree.leaves(expected)):
        np.testing.assert_array_equal(a, b)
    assert np.sum(finished) > 0 and all(np.all(np.isfinite(x)) for x in jax.tree.leaves(state.env_state)
                                        if np.issubdtype(x.dtype, np.floating))
    # The cond schedule redraws at iterations 3 and 7 of the global counter instead: another pool.
    cond = trainers["cond"]
    cond_state, _ = jax.jit(lambda s: cond.iterate(s, hp, 8))(first)
    np.testing.assert_array_equal(cond_state.key, state.key)  # the same random stream otherwise
    assert not np.array_equal(cond_state.reset_pool.obs, state.reset_pool.obs)


def test_blocked_redraw_has_no_per_step_cond_and_trains_a_population():
    trainers = _trainers()  # chunks of 24 / 3 = 8 iterations: two blocks, no remainder
    hp = trainers["cond"].config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    conds = {}
    for mode, trainer in trainers.items():
        axes = trainer_population_axes(trainer, hp)
        state = jax.vmap(trainer.init, in_axes=(0, None), out_axes=axes)(keys, hp)
        chunk = jax.vmap(trainer.train_chunk, in_axes=(axes, None), out_axes=(axes, 0))
        conds[mode] = str(jax.make_jaxpr(chunk)(state, hp)).count(" cond[")
        # make_train vmapped over seeds traces in both modes (whole runs are tested elsewhere).
        shapes = jax.eval_shape(jax.vmap(make_train(trainer.config), in_axes=(0, None)), keys, hp)[1]
        assert shapes.eval_return.shape == (2, trainer.config.num_chunks)
    # The learning schedule's three conds stay conds under the population's vmap; only the
    # redraw's is gone.
    assert conds["blocked"] == conds["cond"] - 1 and conds["blocked"] >= 3
    # One blocked chunk of the population runs: every member learned and redrew its own pool.
    after, metrics = jax.jit(chunk)(state, hp)
    assert int(after.env_steps) == 24 and np.all(np.isfinite(metrics.eval_return))
    assert np.all(after.update_steps > 0) and int(after.nonfinite.max()) == 0
    for member in range(2):
        assert not np.array_equal(after.reset_pool.obs[member], state.reset_pool.obs[member])
    assert not np.array_equal(after.reset_pool.obs[0], after.reset_pool.obs[1])
