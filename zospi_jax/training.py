"""The jitted training step: environments, replay and updates inside one ``lax.scan``.

``make_trainer(config)`` returns pure functions:

* ``init(key, hp) -> TrainState``
* ``train_chunk(state, hp) -> (state, ChunkMetrics)``: ``config.iterations_per_chunk``
  iterations of [step ``num_envs`` envs -> add to replay -> ``updates_per_step`` gradient
  updates (``lax.cond``: none during warm-up)], then one greedy evaluation.
* ``evaluate(actor_params, key) -> returns [eval_episodes]`` (``greedy_episodes``: stops when
  every episode has ended)

``make_train(config)`` composes them into ``train(key, hp) -> (state, metrics)``, one
function that ``jax.jit`` compiles whole and ``jax.vmap`` batches over seeds and over the
traced hyper-parameters. ``zospi_jax.runner.train`` runs the same ``train_chunk`` from a thin
Python loop to show progress and save files between chunks.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax
from brax.envs.base import Env

from envs import EnvInfo
from zospi_jax import guards
from zospi_jax.algorithms import AlgorithmSpec, Networks, Transition, algorithm_spec, make_critic_loss
from zospi_jax.bootstrap import draw_masks
from zospi_jax.normalization import RunningStats, init_stats, normalize, update_stats
from zospi_jax.config import Config, HyperParams, resolve_env
from zospi_jax.networks import Actor, Critic, Params, as_box, init_critics
from zospi_jax.replay import make_replay


@flax.struct.dataclass
class TrainState:
    """Everything that changes during training, as one pytree."""

    actor_params: Params
    actor_target: Params
    critic_params: Params
    """Critic ensemble: every leaf has a leading axis of size num_critics."""
    critic_target: Params
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    replay: Any
    env_state: Any
    """Batched brax ``State`` of the num_envs training environments."""
    reset_pool: Any
    """num_envs fresh reset states: an env that finishes restarts from its slot's state (see
    ``Config.reset_refresh`` and ``Config.reset_redraw``)."""
    episode_return: jax.Array
    """Running undiscounted return of each training env's current episode."""
    key: jax.Array
    env_steps: jax.Array
    update_steps: jax.Array
    obs_stats: RunningStats
    """Running observation mean/variance (updated only when ``config.normalize_obs``)."""
    nonfinite: jax.Array
    """Bitmask of ``guards.QUANTITIES`` that went non-finite first; 0 while all are finite."""
    nonfinite_step: jax.Array
    """Env step at which ``nonfinite`` was first set; -1 while all are finite."""


@flax.struct.dataclass
class ChunkMetrics:
    """What one chunk reports (scalars)."""

    env_steps: jax.Array
    eval_return: jax.Array
    eval_return_std: jax.Array
    train_return: jax.Array
    """Mean return of the training episodes that ended in this chunk (nan if none did)."""
    critic_loss: jax.Array
    actor_loss: jax.Array
    q_mean: jax.Array


class Trainer(NamedTuple):
    config: Config
    env_info: EnvInfo
    nets: Networks
    spec: AlgorithmSpec
    init: Any
    train_chunk: Any
    evaluate: Any
    update: Any
    """One gradient update ``(state, key, hp) -> (state, [critic_loss, actor_loss, q_mean])``
    on a batch sampled from ``state.replay`` (exposed for benchmarks)."""
    policy: Any
    """``(actor_params, obs_stats, obs) -> greedy action`` for raw observations."""
    iterate: Any
    """``(state, hp, length) -> (state, outputs)``: ``length`` iterations without evaluation
    (``length`` static; exposed for benchmarks)."""
    env_step: Any
    """``(env_state, reset_pool, action, key, iteration) -> (env_state, reset_pool, transition,
    done)``: one batched env step with the pool auto-reset (exposed for benchmarks)."""
    redraw_pool: Any
    """``(key, reset_pool) -> reset_pool``: a fresh pool of reset states drawn with ``key``, in
    ``reset_pool``'s dtypes: what every redraw computes (exposed for benchmarks and tests)."""


def population_axes(state: TrainState) -> TrainState:
    """``in_axes`` / ``out_axes`` of a vmapped population's ``TrainState`` (``state`` may be an
    abstract one, e.g. from ``jax.eval_shape``).

    Members step in lockstep, so the step counters (``env_steps``, ``update_steps``) are shared:
    unbatched (``None``); every other leaf is per member (0). This matters for speed: the
    schedule's ``lax.cond``s (learning starts after ``start_steps``, TD3's delayed actor, the
    target updates) branch on the counters, and vmap turns a cond on a BATCHED predicate into a
    select that computes both branches every iteration. ``jax.vmap(make_train(config))`` keeps
    the counters unbatched by itself; a state that is materialised with a population axis
    (chunk by chunk training, benchmarks) needs these axes to keep them so.
    """
    return jax.tree.map(lambda _: 0, state).replace(env_steps=None, update_steps=None)


def trainer_population_axes(trainer: "Trainer", hp: HyperParams) -> TrainState:
    """``population_axes`` of the state ``trainer.init`` builds (traced abstractly, no compute)."""
    return population_axes(jax.eval_shape(trainer.init, jax.random.PRNGKey(0), hp))


def greedy_episodes(env, act, states, max_steps: int) -> tuple[jax.Array, jax.Array]:
    """Steps the batched episodes ``states`` [N] with ``act(obs [N, O]) -> actions [N, A]``
    until every one has ended (``done``) or ``max_steps`` steps have run; returns each
    episode's undiscounted return [N] and the number of steps run.

    A ``lax.while_loop``, not a fixed-length scan: the loop stops with the last episode (as
    rejax's evaluation does), so evaluations of policies that fall early cost a few steps of
    physics instead of ``max_steps``. Rewards after an episode's end are masked out either way.
    Under ``vmap`` (a population) the loop runs until every member's episodes have ended.
    """
    returns, steps, _ = _greedy_loop(env, act, states, max_steps, terms=False)
    return returns, steps


def greedy_episode_terms(env, act, states, max_steps: int) -> dict[str, jax.Array]:
    """``greedy_episodes`` that also takes each episode apart, every entry [N]: ``return``,
    ``length`` (steps until its end), the sum over the episode of every term the env reports in
    ``state.metrics`` under a name containing "reward" (brax's locomotion tasks: forward,
    survival, control...), and ``x_distance``, ``x_position`` at its end less the value the
    reset reports (brax reports 0 there; its starts sit at the origin up to the reset noise),
    where the env reports one. Says which part of a return is staying alive and which is progress."""
    returns, _, terms = _greedy_loop(env, act, states, max_steps, terms=True)
    return {"return": returns, **terms}


def _greedy_loop(env, act, states, max_steps: int, terms: bool):
    n = states.done.shape[0]
    names = sorted(k for k in states.metrics if "reward" in k) if terms else []
    track_x = terms and "x_position" in states.metrics
    zeros = jnp.zeros(n)
    sums = {"length": zeros, **{k: zeros for k in names}} if terms else {}
    if track_x:
        sums["x_last"] = states.metrics["x_position"]

    def running(carry):
        steps, _, _, alive, _ = carry
        return (steps < max_steps) & jnp.any(alive > 0)

    def step(carry):
        steps, s, ret, alive, sums = carry
        s = jax.vmap(env.step)(s, act(s.obs))
        if terms:
            sums = {**sums, "length": sums["length"] + alive, **{k: sums[k] + alive * s.metrics[k] for k in names}}
            if track_x:  # the position after the episode's last step
                sums["x_last"] = jnp.where(alive > 0, s.metrics["x_position"], sums["x_last"])
        return steps + 1, s, ret + alive * s.reward, alive * (1.0 - s.done), sums

    init = (jnp.zeros((), jnp.int32), states, zeros, jnp.ones(n), sums)
    steps, _, returns, _, sums = jax.lax.while_loop(running, step, init)
    if track_x:
        sums["x_distance"] = sums.pop("x_last") - states.metrics["x_position"]
    return returns, steps, sums


def _adam_step(optimizer, params, opt_state, grads, lr):
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, jax.tree.map(lambda u: -lr * u, updates)), opt_state


def _polyak(target, online, tau):
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def make_trainer(config: Config, env: Env | EnvInfo | None = None) -> Trainer:
    """Builds the pure training functions for ``config`` (see the module docstring).

    Args:
        config: the run's settings.
        env: a brax ``Env`` object to train on (then ``config.env`` is only a label; see
            ``envs.wrap_env`` for its time limit and action box), or an ``EnvInfo``; None builds
            the registered ``config.env`` with ``config.env_kwargs``.
    """
    env_info = resolve_env(config, env)
    env = env_info.env
    low, high = env_info.action_low, env_info.action_high
    obs_size, action_size = env_info.observation_size, env.action_size
    nets = Networks(
        actor=Actor(config.actor_hidden, action_size, low, high),
        critic=Critic(config.critic_hidden),
        action_low=as_box(low),
        action_high=as_box(high),
    )
    low, high = nets.action_low, nets.action_high
    spec = algorithm_spec(config)
    critic_loss_fn = make_critic_loss(nets, spec.make_next_value(nets, config, spec))
    actor_loss_fn = spec.make_actor_loss(nets, config)
    optimizer = optax.scale_by_adam()
    replay = make_replay(config)

    def norm(stats: RunningStats, obs: jax.Array) -> jax.Array:
        return normalize(stats, obs) if config.normalize_obs else obs

    def policy(actor_params: Params, obs_stats: RunningStats, obs: jax.Array) -> jax.Array:
        """The greedy action for raw observations (normalised first when configured)."""
        return nets.actor.apply(actor_params, norm(obs_stats, obs))

    num_envs = config.num_envs

    def draw_reset_pool(key):
        """num_envs fresh reset states (the training envs' first states, and the reset pool)."""
        return jax.vmap(env.reset)(jax.random.split(key, num_envs))

    def init(key: jax.Array, hp: HyperParams) -> TrainState:
        del hp
        k_actor, k_critic, k_env, key = jax.random.split(key, 4)
        dummy_obs = jnp.zeros((obs_size,))
        dummy_action = jnp.zeros((action_size,))
        actor_params = nets.actor.init(k_actor, dummy_obs)
        critic_params = init_critics(nets.critic, k_critic, spec.num_critics, dummy_obs, dummy_action)
        # The training envs' first states and the reset pool, from one compiled batched reset
        # (lax.map over the two keys): inlined twice, an MJX reset is compiled twice, which
        # costs tens of seconds on a CPU.
        pools = jax.lax.map(draw_reset_pool, jax.random.split(k_env))
        env_state = jax.tree.map(lambda x: x[0], pools)
        reset_pool = jax.tree.map(lambda x: x[1], pools)
        example = Transition(
            obs=dummy_obs, action=dummy_action, reward=jnp.zeros(()),
            next_obs=dummy_obs, terminated=jnp.zeros(()),
            mask=jnp.ones((spec.num_critics,)) if spec.bootstrap_masks else None,
        )
        return TrainState(
            actor_params=actor_params,
            actor_target=actor_params,
            critic_params=critic_params,
            critic_target=critic_params,
            actor_opt=optimizer.init(actor_params),
            critic_opt=optimizer.init(critic_params),
            replay=replay.init(example),
            env_state=env_state,
            reset_pool=reset_pool,
            episode_return=jnp.zeros((num_envs,)),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
            update_steps=jnp.zeros((), jnp.int32),
            obs_stats=init_stats(obs_size),
            nonfinite=jnp.zeros((), jnp.int32),
            nonfinite_step=jnp.full((), -1, jnp.int32),
        )

    def behaviour_action(key, actor_params, obs, hp, random_phase):
        k_noise, k_uniform, k_choice = jax.random.split(key, 3)
        greedy = nets.actor.apply(actor_params, obs)
        noisy = greedy + hp.expl_noise * nets.half_range * jax.random.normal(k_noise, greedy.shape)
        uniform = jax.random.uniform(k_uniform, greedy.shape, minval=low, maxval=high)
        use_uniform = random_phase | jax.random.bernoulli(k_choice, hp.eps_uniform, (obs.shape[0], 1))
        return jnp.where(use_uniform, uniform, jnp.clip(noisy, low, high))

    def redraw_pool(key, reset_pool):
        """A fresh reset pool drawn with ``key``, in the dtypes of ``reset_pool``."""
        return jax.tree.map(lambda f, p: f.astype(p.dtype), draw_reset_pool(key), reset_pool)

    def step_envs(env_state, reset_pool, action):
        """Steps every env and restarts the finished ones from their slots of ``reset_pool``
        (a select, cheap), keeping the true final obs in the transition; the pool is left as
        it is. Returns ``(env_state, transition, done)``."""
        next_state = jax.vmap(env.step)(env_state, action)
        done = next_state.done
        terminated = done * (1.0 - next_state.info["truncation"])
        transition = Transition(
            obs=env_state.obs, action=action, reward=next_state.reward,
            next_obs=next_state.obs, terminated=terminated,
        )

        def pick(fresh, stepped):
            mask = jnp.reshape(done > 0, done.shape + (1,) * (stepped.ndim - done.ndim))
            return jnp.where(mask, fresh.astype(stepped.dtype), stepped)

        return jax.tree.map(pick, reset_pool, next_state), transition, done

    def env_step(env_state, reset_pool, action, key, iteration):
        """Steps every env; auto-resets the finished ones, keeping the true final obs.

        A finished env restarts from its slot of ``reset_pool`` (``step_envs``); the pool is
        redrawn with one batched reset (``redraw_pool(key, ...)``) every
        ``config.reset_refresh`` iterations, under a ``lax.cond`` on the shared iteration
        counter, so it stays a cond under a population's vmap. Resetting on demand instead runs
        ``vmap(env.reset)`` for all envs on nearly every step of a locomotion task (some env of
        1024 finishes on most steps), a cost the size of a physics step on MJX. This is the
        ``reset_redraw="cond"`` schedule; ``iterate`` with ``"blocked"`` calls ``step_envs``
        and ``redraw_pool`` itself.
        """
        env_state, transition, done = step_envs(env_state, reset_pool, action)
        reset_pool = jax.lax.cond(
            (iteration + 1) % config.reset_refresh == 0,
            lambda: redraw_pool(key, reset_pool),
            lambda: reset_pool,
        )
        return env_state, reset_pool, transition, done

    def update(state, key, hp):
        k_sample, k_critic, k_actor = jax.random.split(key, 3)
        batch = replay.sample(state.replay, k_sample).experience
        batch = batch.replace(obs=norm(state.obs_stats, batch.obs), next_obs=norm(state.obs_stats, batch.next_obs))
        (critic_loss, q_mean), critic_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(
            state.critic_params, state.critic_target, state.actor_target, batch, k_critic, hp
        )
        critic_params, critic_opt = _adam_step(
            optimizer, state.critic_params, state.critic_opt, critic_grads, hp.critic_lr
        )

        def actor_step(_):
            (loss, _), grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(
                state.actor_params, critic_params, batch.obs, k_actor, hp
            )
            params, opt = _adam_step(optimizer, state.actor_params, state.actor_opt, grads, hp.actor_lr)
            return params, opt, loss

        def no_actor_step(_):
            return state.actor_params, state.actor_opt, jnp.zeros(())

        actor_params, actor_opt, actor_loss = jax.lax.cond(
            state.update_steps % spec.actor_every == 0, actor_step, no_actor_step, None
        )
        do_target = state.update_steps % spec.target_every == 0
        actor_target, critic_target = jax.lax.cond(
            do_target,
            lambda: (_polyak(state.actor_target, actor_params, hp.tau),
                     _polyak(state.critic_target, critic_params, hp.tau)),
            lambda: (state.actor_target, state.critic_target),
        )
        state = state.replace(
            actor_params=actor_params, actor_target=actor_target,
            critic_params=critic_params, critic_target=critic_target,
            actor_opt=actor_opt, critic_opt=critic_opt,
            update_steps=state.update_steps + 1,
        )
        return state, jnp.stack([critic_loss, actor_loss, q_mean])

    def iteration(state: TrainState, hp: HyperParams, redraw: bool = True):
        """One training iteration. ``redraw`` (Python-static): True redraws the reset pool on
        the global schedule (``env_step``'s cond) and returns the per-iteration outputs; False
        never redraws and returns ``(outputs, k_reset)``, the key this iteration's redraw would
        have used, for ``iterate``'s blocked schedule to redraw with after a block."""
        key, k_act, k_reset, k_update = jax.random.split(state.key, 4)
        obs = state.env_state.obs
        if config.normalize_obs:
            state = state.replace(obs_stats=update_stats(state.obs_stats, obs))
        random_phase = state.env_steps < config.start_steps
        action = behaviour_action(k_act, state.actor_params, norm(state.obs_stats, obs), hp, random_phase)
        if redraw:
            env_state, reset_pool, transition, done = env_step(
                state.env_state, state.reset_pool, action, k_reset, state.env_steps // num_envs
            )
        else:
            env_state, transition, done = step_envs(state.env_state, state.reset_pool, action)
            reset_pool = state.reset_pool
        if spec.bootstrap_masks:
            key, k_mask = jax.random.split(key)
            transition = transition.replace(mask=draw_masks(k_mask, hp.mask_prob, num_envs, spec.num_critics))
        episode_return = state.episode_return + transition.reward
        finished = done > 0
        finished_return_sum = jnp.sum(jnp.where(finished, episode_return, 0.0))
        state = state.replace(
            replay=replay.add(state.replay, transition),
            env_state=env_state,
            reset_pool=reset_pool,
            episode_return=jnp.where(finished, 0.0, episode_return),
            key=key,
            env_steps=state.env_steps + num_envs,
        )

        def learn(s):
            s, losses = jax.lax.scan(
                lambda c, k: update(c, k, hp), s, jax.random.split(k_update, config.updates_per_step)
            )
            return s, jnp.mean(losses, axis=0), jnp.ones(())

        def warm_up(s):
            return s, jnp.zeros((3,)), jnp.zeros(())

        state, losses, learned = jax.lax.cond(state.env_steps > config.start_steps, learn, warm_up, state)
        mask = guards.nonfinite_mask(transition.reward, losses, state.actor_params, state.critic_params)
        nonfinite, nonfinite_step = guards.fold(state.nonfinite, state.nonfinite_step, mask, state.env_steps)
        state = state.replace(nonfinite=nonfinite, nonfinite_step=nonfinite_step)
        outputs = (losses, learned, finished_return_sum, jnp.sum(finished))
        return state, (outputs if redraw else (outputs, k_reset))

    def evaluate(actor_params: Params, key: jax.Array, obs_stats: RunningStats) -> jax.Array:
        """Undiscounted returns of ``eval_episodes`` greedy episodes run in parallel."""
        states = jax.vmap(env.reset)(jax.random.split(key, config.eval_episodes))
        returns, _ = greedy_episodes(env, lambda obs: policy(actor_params, obs_stats, obs), states,
                                     env_info.episode_length)
        return returns

    def iterate(state: TrainState, hp: HyperParams, length: int):
        """``length`` training iterations (no evaluation); returns per-iteration outputs, each
        leaf stacked to ``[length, ...]`` in iteration order.

        ``config.reset_redraw == "cond"``: one ``lax.scan`` of ``iteration``, whose env step
        redraws the reset pool under a ``lax.cond`` on the global iteration counter.
        ``"blocked"``: an outer scan over ``length // reset_refresh`` blocks, each an inner scan
        of ``reset_refresh`` iterations that never redraw, then one unconditional redraw with
        the key the block's last iteration would have used; the ``length % reset_refresh``
        iterations left over (all of them when ``length < reset_refresh``) run the cond way.
        A call that starts at an iteration count that is a multiple of ``reset_refresh`` draws
        the same keys and redraws at the same points as the cond schedule, so it computes the
        same result, up to the float rounding of a differently fused program (on the CPU: keys,
        pool and maze env states bit for bit, some learning floats one ulp apart; chaotic
        physics would amplify such ulps over a run). A call that starts elsewhere redraws at its
        own block ends instead of the global counter's, so the pool is at most about
        2 x ``reset_refresh`` iterations old (statistically the same; not the same stream).
        """
        def plain(s, n):
            return jax.lax.scan(lambda c, _: iteration(c, hp), s, None, length=n)

        refresh = config.reset_refresh
        blocks, rest = divmod(length, refresh)
        if config.reset_redraw == "cond" or blocks == 0:
            return plain(state, length)

        def block(s, _):
            s, (outputs, k_reset) = jax.lax.scan(lambda c, _: iteration(c, hp, redraw=False), s, None,
                                                 length=refresh)
            return s.replace(reset_pool=redraw_pool(k_reset[-1], s.reset_pool)), outputs

        state, outputs = jax.lax.scan(block, state, None, length=blocks)
        outputs = jax.tree.map(lambda x: x.reshape((blocks * refresh,) + x.shape[2:]), outputs)
        if rest:
            state, tail = plain(state, rest)
            outputs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), outputs, tail)
        return state, outputs

    def train_chunk(state: TrainState, hp: HyperParams):
        state, (losses, learned, ret_sum, ret_count) = iterate(state, hp, config.iterations_per_chunk)
        key, k_eval = jax.random.split(state.key)
        state = state.replace(key=key)
        returns = evaluate(state.actor_params, k_eval, state.obs_stats)
        mean_losses = jnp.sum(losses, axis=0) / jnp.maximum(jnp.sum(learned), 1.0)
        count = jnp.sum(ret_count)
        metrics = ChunkMetrics(
            env_steps=state.env_steps,
            eval_return=jnp.mean(returns),
            eval_return_std=jnp.std(returns),
            train_return=jnp.where(count > 0, jnp.sum(ret_sum) / jnp.maximum(count, 1), jnp.nan),
            critic_loss=mean_losses[0],
            actor_loss=mean_losses[1],
            q_mean=mean_losses[2],
        )
        return state, metrics

    return Trainer(config, env_info, nets, spec, init, train_chunk, evaluate, update, policy, iterate, env_step,
                   redraw_pool)


def make_train(config: Config, env: Env | EnvInfo | None = None):
    """The whole run as one pure function ``train(key, hp) -> (TrainState, ChunkMetrics)``.

    Metrics leaves are stacked over chunks ([num_chunks]). Jit it, or vmap it over keys and
    ``HyperParams`` leaves to train a population in one compiled call. ``env``: as in
    ``make_trainer``.
    """
    trainer = make_trainer(config, env)

    def train(key: jax.Array, hp: HyperParams):
        state = trainer.init(key, hp)
        return jax.lax.scan(lambda s, _: trainer.train_chunk(s, hp), state, None, length=config.num_chunks)

    return train
