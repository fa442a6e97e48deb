"""The jitted training step: environments, replay and updates inside one ``lax.scan``.

``make_trainer(config)`` returns pure functions:

* ``init(key, hp) -> TrainState``
* ``train_chunk(state, hp) -> (state, ChunkMetrics)``: ``config.iterations_per_chunk``
  iterations of [step ``num_envs`` envs -> add to replay -> ``updates_per_step`` gradient
  updates (``lax.cond``: none during warm-up)], then one greedy evaluation.
* ``evaluate(actor_params, key) -> returns [eval_episodes]`` (``greedy_episodes``: stops when
  every episode has ended)

Each iteration is the two named stages, pure functions of the state pytree (brax's and
rejax's shape): ``make_collect`` (behaviour action, batched env step, auto-reset from the reset
pool, replay insert) and ``make_learn`` (critic and actor updates, targets); ``make_evaluate``
is the greedy evaluation. ``make_parts`` builds what they share (env, networks, losses,
optimiser, replay) once.

It sits above the pure pieces (``zospi_jax.core``), the algorithms and the config, and imports
them; none of them imports it.

``make_train(config)`` composes them into ``train(key, hp) -> (state, metrics)``, one
function that ``jax.jit`` compiles whole and ``jax.vmap`` batches over seeds and over the
traced hyper-parameters. ``zospi_jax.run.driver.run`` runs the same ``train_chunk`` from one Python
loop to show progress and save files between chunks.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax
from brax.envs.base import Env

from zospi_jax.envs import EnvInfo
from zospi_jax.envs.mjx_options import apply_mjx_options
from zospi_jax.core import guards
from zospi_jax.algos import Algorithm, LearnerView, Networks, Schedule, Transition
from zospi_jax.core.bootstrap import draw_masks
from zospi_jax.core.normalization import RunningStats, init_stats, normalize, update_stats
from zospi_jax.config import Config, HyperParams, resolve_env
from zospi_jax.core.networks import Params, as_box, init_critics
from zospi_jax.core.replay import make_replay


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
    ``Config.reset_refresh``)."""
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
    extra: Any = None
    """The algorithm's own state (``Algorithm.make_extra``: a temperature, a further network, ...); None when
    it keeps none."""

    def view(self, critic_params: Params | None = None) -> LearnerView:
        """What the losses read (``algos.LearnerView``), with ``critic_params`` as the online
        critics when given."""
        return LearnerView(actor=self.actor_params, actor_target=self.actor_target,
                           critic=self.critic_params if critic_params is None else critic_params,
                           critic_target=self.critic_target, extra=self.extra)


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
    diagnostics: jax.Array
    """[D] the algorithm's diagnostics (``Algorithm.diagnostics``, in that order), averaged over
    the chunk's actor steps (nan when none ran); [0] with ``config.diagnostics`` off."""


class Trainer(NamedTuple):
    config: Config
    env_info: EnvInfo
    nets: Networks
    algorithm: Algorithm
    schedule: Schedule
    init: Any
    train_chunk: Any
    evaluate: Any
    update: Any
    """One gradient update ``(state, key, hp) -> (state, ([critic_loss, actor_loss, q_mean],
    diagnostics [D], actor_stepped))`` on a batch sampled from ``state.replay`` (exposed for
    benchmarks)."""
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
    learn: Any = None
    """The learning stage of one iteration, as the step runs it: ``(state, hp, key) -> (state,
    losses, learned, diagnostics_sum, actor_steps)`` (``make_learn``; exposed for benchmarks)."""


def population_axes(state: TrainState) -> TrainState:
    """``in_axes`` / ``out_axes`` of a vmapped population's ``TrainState`` (``state`` may be an
    abstract one, e.g. from ``jax.eval_shape``).

    Members step in lockstep, so the step counters (``env_steps``, ``update_steps``) are shared:
    unbatched (``None``); every other leaf is per member (0). This matters for speed: the
    schedule's ``lax.cond``s (learning starts after ``start_steps``, a delayed actor, the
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


class Parts(NamedTuple):
    """What every stage of training is built from, made once per config by ``make_parts``."""

    config: Config
    env_info: EnvInfo
    nets: Networks
    algorithm: Algorithm
    schedule: Schedule
    replay: Any
    """flashbax buffer (``init / add / sample``) of ``Transition``s."""
    actor_optimizer: optax.GradientTransformation
    """The algorithm's actor transform (Adam's moment estimates by default); the learning rate
    (traced) is applied after it."""
    critic_optimizer: optax.GradientTransformation
    """Likewise for the critics."""
    critic_loss: Any
    actor_loss: Any
    extra: Any
    """The algorithm's ``ExtraState`` (init and update of its own state), or None."""

    def norm(self, stats: RunningStats, obs: jax.Array) -> jax.Array:
        """``obs`` normalised by ``stats`` when ``config.normalize_obs``, else as it is."""
        return normalize(stats, obs) if self.config.normalize_obs else obs

    def policy(self, actor_params: Params, obs_stats: RunningStats, obs: jax.Array) -> jax.Array:
        """The greedy action for raw observations (normalised first when configured)."""
        return self.nets.actor.apply(actor_params, self.norm(obs_stats, obs))


def make_parts(config: Config, env: Env | EnvInfo | None = None) -> Parts:
    """Builds the env, the networks, the algorithm's losses, the optimiser and the replay
    buffer of ``config``.

    Args:
        config: the run's settings.
        env: a brax ``Env`` object to train on (then ``config.env`` is only a label; see
            ``envs.wrap_env`` for its time limit and action box), or an ``EnvInfo``; None builds
            the registered ``config.env`` with ``config.env_kwargs`` (and the MJX solver
            settings of a brax task).
    """
    env_info = resolve_env(config, env)
    if env is None:
        apply_mjx_options(env_info.raw, config.mjx_solver, config.mjx_iterations, config.mjx_ls_iterations,
                          config.mjx_jacobian)
    low, high = env_info.action_low, env_info.action_high
    algorithm = config.algorithm
    nets = Networks(
        actor=algorithm.make_actor(config, env_info.env.action_size, low, high),
        critic=algorithm.make_critic(config),
        action_low=as_box(low),
        action_high=as_box(high),
    )
    actor_optimizer, critic_optimizer = algorithm.make_optimizers(config)
    return Parts(
        config=config, env_info=env_info, nets=nets, algorithm=algorithm, schedule=algorithm.schedule(config),
        replay=make_replay(config), actor_optimizer=actor_optimizer, critic_optimizer=critic_optimizer,
        critic_loss=algorithm.make_critic_loss(nets, algorithm.make_next_value(nets, config)),
        actor_loss=algorithm.make_actor_loss(nets, config),
        extra=algorithm.make_extra(nets, config) if algorithm.make_extra is not None else None,
    )


def make_init(parts: Parts):
    """``init(key, hp) -> TrainState``: fresh networks (targets equal to them), optimiser
    states, an empty replay buffer, the training envs' first states and the reset pool."""
    config, nets, spec, env = parts.config, parts.nets, parts.schedule, parts.env_info.env
    obs_size, action_size = parts.env_info.observation_size, env.action_size

    def init(key: jax.Array, hp: HyperParams) -> TrainState:
        del hp
        k_actor, k_critic, k_env, key = jax.random.split(key, 4)
        # The algorithm's own state draws from a key of its own, so that adding one leaves the
        # other draws (and so the runs of the algorithms that keep none) as they were.
        extra = parts.extra.init(jax.random.fold_in(k_actor, 1)) if parts.extra is not None else None
        dummy_obs = jnp.zeros((obs_size,))
        dummy_action = jnp.zeros((action_size,))
        actor_params = nets.actor.init(k_actor, dummy_obs)
        critic_params = init_critics(nets.critic, k_critic, spec.num_critics, dummy_obs, dummy_action)
        # The training envs' first states and the reset pool, from one compiled batched reset
        # (lax.map over the two keys): inlined twice, an MJX reset is compiled twice, which
        # costs tens of seconds on a CPU.
        pools = jax.lax.map(lambda k: draw_reset_pool(env, k, config.num_envs), jax.random.split(k_env))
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
            actor_opt=parts.actor_optimizer.init(actor_params),
            critic_opt=parts.critic_optimizer.init(critic_params),
            replay=parts.replay.init(example),
            env_state=jax.tree.map(lambda x: x[0], pools),
            reset_pool=jax.tree.map(lambda x: x[1], pools),
            episode_return=jnp.zeros((config.num_envs,)),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
            update_steps=jnp.zeros((), jnp.int32),
            obs_stats=init_stats(obs_size),
            nonfinite=jnp.zeros((), jnp.int32),
            nonfinite_step=jnp.full((), -1, jnp.int32),
            extra=extra,
        )

    return init


def draw_reset_pool(env, key: jax.Array, num_envs: int):
    """``num_envs`` fresh reset states (the training envs' first states, and the reset pool)."""
    return jax.vmap(env.reset)(jax.random.split(key, num_envs))


class Collect(NamedTuple):
    """The collection stage (``make_collect``) and its pieces, each a pure function."""

    collect: Any
    """``(state, hp, k_act, k_reset, k_mask) -> (state, transition, done)``: one behaviour
    action per env (``k_act``), one batched env step with the pool auto-reset (``k_reset``
    redraws the pool when due), the bootstrap masks (``k_mask``, when the schedule asks for them) and the transition
    added to the replay buffer."""
    behaviour_action: Any
    """``(key, actor_params, obs, hp, random_phase) -> actions``: uniform during warm-up and
    with probability ``eps_uniform``, else the actor's plus Gaussian noise, clipped to the box."""
    env_step: Any
    """``(env_state, reset_pool, action, key, iteration) -> (env_state, reset_pool, transition,
    done)``: one batched env step; the pool is redrawn every ``reset_refresh`` iterations."""
    redraw_pool: Any
    """``(key, reset_pool) -> reset_pool``: a fresh pool drawn with ``key``, in the old dtypes."""


def make_collect(parts: Parts) -> Collect:
    """The collection stage: behaviour action, batched env step, auto-reset, replay insert."""
    config, nets, spec, env = parts.config, parts.nets, parts.schedule, parts.env_info.env
    num_envs = config.num_envs
    behaviour_action = parts.algorithm.make_behaviour(nets, config)

    def redraw_pool(key, reset_pool):
        return jax.tree.map(lambda f, p: f.astype(p.dtype), draw_reset_pool(env, key, num_envs), reset_pool)

    def env_step(env_state, reset_pool, action, key, iteration):
        """Steps every env; a finished one restarts from its slot of ``reset_pool`` (a select,
        cheap) and its transition keeps the true final obs. The pool is redrawn with one
        batched reset every ``config.reset_refresh`` iterations, under a ``lax.cond`` on the
        shared iteration counter, so it stays a cond under a population's vmap. Resetting on
        demand instead runs ``vmap(env.reset)`` for all envs on nearly every step of a
        locomotion task (some env of 1024 finishes on most steps), a cost the size of a physics
        step on MJX."""
        next_state = jax.vmap(env.step)(env_state, action)
        done = next_state.done
        transition = Transition(
            obs=env_state.obs, action=action, reward=next_state.reward,
            next_obs=next_state.obs, terminated=done * (1.0 - next_state.info["truncation"]),
        )

        def pick(fresh, stepped):
            mask = jnp.reshape(done > 0, done.shape + (1,) * (stepped.ndim - done.ndim))
            return jnp.where(mask, fresh.astype(stepped.dtype), stepped)

        env_state = jax.tree.map(pick, reset_pool, next_state)
        reset_pool = jax.lax.cond((iteration + 1) % config.reset_refresh == 0,
                                  lambda: redraw_pool(key, reset_pool), lambda: reset_pool)
        return env_state, reset_pool, transition, done

    def collect(state: TrainState, hp: HyperParams, k_act, k_reset, k_mask=None):
        obs = state.env_state.obs
        if config.normalize_obs:
            state = state.replace(obs_stats=update_stats(state.obs_stats, obs))
        random_phase = state.env_steps < config.start_steps
        action = behaviour_action(k_act, state.actor_params, parts.norm(state.obs_stats, obs), hp, random_phase)
        env_state, reset_pool, transition, done = env_step(
            state.env_state, state.reset_pool, action, k_reset, state.env_steps // num_envs)
        if spec.bootstrap_masks:
            transition = transition.replace(mask=draw_masks(k_mask, spec.bootstrap_keep(hp), num_envs, spec.num_critics))
        state = state.replace(replay=parts.replay.add(state.replay, transition), env_state=env_state,
                              reset_pool=reset_pool, env_steps=state.env_steps + num_envs)
        return state, transition, done

    return Collect(collect, behaviour_action, env_step, redraw_pool)


class Learn(NamedTuple):
    """The learning stage (``make_learn``)."""

    learn: Any
    """``(state, hp, key) -> (state, losses [3], learned, diagnostics_sum [D], actor_steps)``:
    ``updates_per_step`` updates once warm-up is over (``lax.cond``), else none; ``losses`` is
    their mean (critic loss, actor loss, Q), ``learned`` 1.0 when they ran; the diagnostics are
    summed over the ``actor_steps`` updates whose actor stepped."""
    update: Any
    """``(state, key, hp) -> (state, (losses [3], diagnostics [D], actor_stepped))``: one
    gradient update on a batch sampled from the replay buffer."""


def make_learn(parts: Parts) -> Learn:
    """The learning stage: critic update, the algorithm's actor step on its schedule, and the
    Polyak-averaged targets (``optax.incremental_update``)."""
    config, spec = parts.config, parts.schedule
    names = parts.algorithm.diagnostics if config.diagnostics else ()

    def update(state, key, hp):
        k_sample, k_critic, k_actor = jax.random.split(key, 3)
        batch = parts.replay.sample(state.replay, k_sample).experience
        batch = batch.replace(obs=parts.norm(state.obs_stats, batch.obs),
                              next_obs=parts.norm(state.obs_stats, batch.next_obs))
        (critic_loss, q_mean), critic_grads = jax.value_and_grad(parts.critic_loss, has_aux=True)(
            state.critic_params, state.view(), batch, k_critic, hp)
        critic_params, critic_opt = _adam_step(parts.critic_optimizer, state.critic_params, state.critic_opt,
                                               critic_grads, hp.critic_lr)

        def actor_step(_):
            (loss, aux), grads = jax.value_and_grad(parts.actor_loss, has_aux=True)(
                state.actor_params, state.view(critic_params), batch.obs, k_actor, hp)
            params, opt = _adam_step(parts.actor_optimizer, state.actor_params, state.actor_opt, grads, hp.actor_lr)
            extra = parts.extra.update(state.extra, aux, hp) if parts.extra is not None else state.extra
            diagnostics = jnp.stack([jnp.asarray(aux[n], jnp.float32) for n in names]) if names else jnp.zeros((0,))
            return params, opt, loss, extra, diagnostics

        def no_actor_step(_):
            return state.actor_params, state.actor_opt, jnp.zeros(()), state.extra, jnp.zeros((len(names),))

        stepped = state.update_steps % spec.actor_every == 0
        actor_params, actor_opt, actor_loss, extra, diagnostics = jax.lax.cond(stepped, actor_step, no_actor_step,
                                                                               None)
        def polyak(target, online):
            return optax.incremental_update(online, target, hp.tau)

        if spec.actor_target:
            actor_target, critic_target = jax.lax.cond(
                state.update_steps % spec.target_every == 0,
                lambda: (polyak(state.actor_target, actor_params), polyak(state.critic_target, critic_params)),
                lambda: (state.actor_target, state.critic_target),
            )
        else:  # the algorithm reads no target actor: only the critics' targets move
            actor_target = state.actor_target
            critic_target = jax.lax.cond(state.update_steps % spec.target_every == 0,
                                         lambda: polyak(state.critic_target, critic_params),
                                         lambda: state.critic_target)
        state = state.replace(
            actor_params=actor_params, actor_target=actor_target,
            critic_params=critic_params, critic_target=critic_target,
            actor_opt=actor_opt, critic_opt=critic_opt, update_steps=state.update_steps + 1, extra=extra,
        )
        return state, (jnp.stack([critic_loss, actor_loss, q_mean]), diagnostics, stepped.astype(jnp.float32))

    def learn(state: TrainState, hp: HyperParams, key: jax.Array):
        def updates(s):
            s, (losses, diagnostics, stepped) = jax.lax.scan(lambda c, k: update(c, k, hp), s,
                                                             jax.random.split(key, config.updates_per_step))
            return s, jnp.mean(losses, axis=0), jnp.ones(()), jnp.sum(diagnostics * stepped[:, None], 0), jnp.sum(stepped)

        def warm_up(s):
            return s, jnp.zeros((3,)), jnp.zeros(()), jnp.zeros((len(names),)), jnp.zeros(())

        return jax.lax.cond(state.env_steps > config.start_steps, updates, warm_up, state)

    return Learn(learn, update)


def make_evaluate(parts: Parts):
    """``evaluate(actor_params, key, obs_stats) -> returns [eval_episodes]``: undiscounted
    returns of greedy episodes from fresh resets, run in parallel (``greedy_episodes``)."""
    config, env_info = parts.config, parts.env_info

    def evaluate(actor_params: Params, key: jax.Array, obs_stats: RunningStats) -> jax.Array:
        states = jax.vmap(env_info.env.reset)(jax.random.split(key, config.eval_episodes))
        returns, _ = greedy_episodes(env_info.env, lambda obs: parts.policy(actor_params, obs_stats, obs), states,
                                     env_info.episode_length)
        return returns

    return evaluate


def make_trainer(config: Config, env: Env | EnvInfo | None = None) -> Trainer:
    """Builds the pure training functions for ``config`` (see the module docstring) from its
    stages: ``make_collect``, ``make_learn`` and ``make_evaluate``."""
    parts = make_parts(config, env)
    collecting, learning, evaluate = make_collect(parts), make_learn(parts), make_evaluate(parts)

    def iteration(state: TrainState, hp: HyperParams):
        """Collect one vectorised step, then learn; returns the iteration's outputs."""
        key, k_act, k_reset, k_learn = jax.random.split(state.key, 4)
        k_mask = None
        if parts.schedule.bootstrap_masks:
            key, k_mask = jax.random.split(key)
        state, transition, done = collecting.collect(state, hp, k_act, k_reset, k_mask)
        state = state.replace(key=key)
        episode_return = state.episode_return + transition.reward
        finished = done > 0
        finished_return_sum = jnp.sum(jnp.where(finished, episode_return, 0.0))
        state = state.replace(episode_return=jnp.where(finished, 0.0, episode_return))
        state, losses, learned, diagnostics, actor_steps = learning.learn(state, hp, k_learn)
        mask = guards.nonfinite_mask(transition.reward, losses, state.actor_params, state.critic_params)
        nonfinite, nonfinite_step = guards.fold(state.nonfinite, state.nonfinite_step, mask, state.env_steps)
        state = state.replace(nonfinite=nonfinite, nonfinite_step=nonfinite_step)
        return state, (losses, learned, finished_return_sum, jnp.sum(finished), diagnostics, actor_steps)

    def iterate(state: TrainState, hp: HyperParams, length: int):
        """``length`` training iterations (no evaluation); per-iteration outputs stacked."""
        return jax.lax.scan(lambda c, _: iteration(c, hp), state, None, length=length)

    def train_chunk(state: TrainState, hp: HyperParams):
        state, (losses, learned, ret_sum, ret_count, diagnostics, actor_steps) = iterate(
            state, hp, config.iterations_per_chunk)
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
            diagnostics=jnp.where(jnp.sum(actor_steps) > 0,
                                  jnp.sum(diagnostics, axis=0) / jnp.maximum(jnp.sum(actor_steps), 1.0), jnp.nan),
        )
        return state, metrics

    return Trainer(config, parts.env_info, parts.nets, parts.algorithm, parts.schedule, make_init(parts), train_chunk,
                   evaluate,
                   learning.update, parts.policy, iterate, collecting.env_step, collecting.redraw_pool, learning.learn)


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
