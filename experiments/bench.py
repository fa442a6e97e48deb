"""Training-step benchmarks on brax tasks, one run on one device, a table printed last.

    python -m experiments.bench --envs hopper --num-envs 1024 --e2e-steps 50000 --out bench.json

Measures, side by side in one process:
1. overhead: env-steps/s of this project's training step with updates switched off (warm-up
   branch only: act, step, auto-reset, replay insert) against bare ``jit(scan(vmap(env.step)))``
   on the same env and batch, both timed as one compiled ``lax.scan`` of ``--iterations``
   steps after a warm-up call (``Trainer.iterate``: no evaluation inside).
2. compile: first-call (trace + compile) time of the full training chunk per env.
3. end to end: wall time of ``--e2e-steps`` env steps of hopper with ZOSPI (this project),
   TD3 (this project, the same trainer) and TD3 (rejax, if installed) at matched settings:
   1 env, batch 256, one update per env step, 256x256 networks, 10k random steps first, 128
   greedy evaluation episodes (rejax evaluates before training too); population 1 and
   ``--e2e-population`` agents vmapped in one call.
4. profile: where one training iteration's time goes at the locomotion table's settings
   (``--profile-envs`` envs, ``--profile-updates`` updates per iteration, batch 256, 256x256
   networks, ``--profile-population`` seeds vmapped): bare env physics, acting + auto-reset +
   replay insert, the gradient updates, and replay sampling alone, each as its own compiled
   scan on the same filled state (``zospi_jax.run.bench.time_parts``, as ``zospi bench`` times them) (best of two calls; the parts are separate programs, so their
   fractions need not add up to one exactly); printed as fractions of the full iteration, with the wall
   time that a 300k-step run at these settings would take (evaluation not included).
Update throughput (ZOSPI vs TD3 updates/s) is ``experiments/bench_updates.py``.
``--small`` (tests) uses the maze, tiny networks and batches.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import tyro

from zospi_jax.envs import BRAX_BACKENDS, env_names, make_env
from experiments.common import ScriptError, exit_on_script_error, report_head, require_positive, timed, write_json
from zospi_jax import Config
from zospi_jax.algos import algorithm_names
from zospi_jax.run.bench import best_time, time_parts
from zospi_jax.trainer import make_train, make_trainer

NETWORKS = dict(batch_size=256, actor_hidden=(256, 256), critic_hidden=(256, 256))
SMALL_NETWORKS = dict(batch_size=16, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2)


OVERHEAD_TARGET = 1.10  # the training step's target: at most 10% over bare stepping ...
OVERHEAD_TARGET_MIN_ENVS = 1024  # ... at 1024 envs and more


def overhead(env_name: str, num_envs: int, iterations: int, backend: str, sizes: dict = NETWORKS,
             bare_iter: float | None = None):
    """Env-steps/s of the training step with no updates vs bare batched env stepping.

    Returns ``(row, split)``: the row, and ``split()``, which times the parts of this row's
    training step on its own trainer and state (``split_parts``) for the caller to add when it
    chooses. The row records ``reset_refresh``; ``bare_iter`` (seconds per bare step) reuses a bare
    figure measured before instead of timing it again.
    ``added_ms_per_step`` is the difference in milliseconds per vectorised step;
    ``env_state_arrays`` and ``env_state_bytes_per_env`` size the env state that every step's
    auto-reset selects over (leaf by leaf, from the reset pool)."""
    config = Config.from_dict(dict(env=env_name, backend=backend, num_envs=num_envs, eval_every=num_envs, total_steps=num_envs,
                    start_steps=10**9, eval_episodes=1, buffer_size=max(num_envs * (iterations + 1), 256),
                    **sizes))
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)

    def train_steps(s):
        return trainer.iterate(s, hp, iterations)[0]

    train_iter = best_time(jax.jit(train_steps), state) / iterations

    if bare_iter is None:
        bare_iter = bare_step_time(env_name, backend, num_envs, iterations)
    ratio = train_iter / bare_iter
    row = dict(env=env_name, num_envs=num_envs, reset_refresh=config.reset_refresh,
               train_step_env_steps_per_s=num_envs / train_iter,
               bare_env_steps_per_s=num_envs / bare_iter, overhead_ratio=ratio,
               added_ms_per_step=1e3 * (train_iter - bare_iter),
               target_met=bool(ratio <= OVERHEAD_TARGET) if num_envs >= OVERHEAD_TARGET_MIN_ENVS else None,
               env_state_arrays=len(jax.tree.leaves(state.env_state)),
               env_state_bytes_per_env=sum(x.nbytes for x in jax.tree.leaves(state.env_state)) // num_envs)
    return row, lambda: split_parts(trainer, state, iterations, bare_iter, train_iter)


def split_parts(trainer, state, iterations: int, bare_iter: float, train_iter: float) -> dict:
    """The split of an ``overhead`` row, given its bare and training-step seconds: ``step_ms``
    from two more compiled scans, ``autoreset`` (the trainer's env step, physics plus the select
    from the reset pool, with the pool never redrawn) and ``autoreset_refresh`` (the same with the
    pool redrawn every ``reset_refresh`` steps, as in training), beside physics and the training
    step; the rest of the training step (acting, replay insert, bookkeeping, the skipped-update
    cond) is what remains. They time the cond schedule's env step (``Trainer.env_step``).
    ``pool_draw_ms`` times one redraw (``Trainer.redraw_pool``) on its own."""
    step_ms = {"physics": 1e3 * bare_iter, "train_step": 1e3 * train_iter}
    for name, refresh in (("autoreset", False), ("autoreset_refresh", True)):
        step_ms[name] = 1e3 * autoreset_step_time(trainer, state, iterations, refresh)
    # What one redraw computes, timed alone: the redraw's share of a step would be a
    # reset_refresh-th of it if the cond around it cost nothing.
    draw = jax.jit(trainer.redraw_pool)
    return dict(step_ms=step_ms, pool_draw_ms=1e3 * best_time(draw, jax.random.PRNGKey(2), state.reset_pool))


def overhead_rows(env_name: str, num_envs: int, iterations: int, backend: str, sizes: dict = NETWORKS,
                  parts: bool = False, emit=lambda row: None) -> list[dict]:
    """The ``overhead`` row of one env and width; ``parts`` adds its split once the row is timed.
    ``emit(row)`` is called as soon as the row is timed and again when its parts are added (the
    same dict), so that a call cut short keeps what was measured."""
    row, split = overhead(env_name, num_envs, iterations, backend, sizes)
    emit(row)
    if parts:
        row.update(split())
        emit(row)
    return [row]


def autoreset_step_time(trainer, state, iterations: int, refresh: bool) -> float:
    """Seconds per batched step of ``autoreset_steps``."""
    run = jax.jit(autoreset_steps(trainer, iterations, refresh))
    return best_time(run, state.env_state, state.reset_pool, jax.random.PRNGKey(1)) / iterations


def autoreset_steps(trainer, iterations: int, refresh: bool):
    """``(env_state, reset_pool, key) -> (env_state, reset_pool)``: ``iterations`` of the
    trainer's auto-resetting env step, uniform actions in [-1, 1] as in ``bare_step_time``;
    ``refresh=False`` holds the iteration counter where the pool is never redrawn (with
    ``reset_refresh`` > 1)."""
    num_envs, action_size = trainer.config.num_envs, trainer.env_info.env.action_size

    def run(env_state, reset_pool, key):
        def body(carry, k):
            env_state, reset_pool, i = carry
            k_action, k_reset = jax.random.split(k)
            action = jax.random.uniform(k_action, (num_envs, action_size), minval=-1, maxval=1)
            env_state, reset_pool, _, _ = trainer.env_step(env_state, reset_pool, action, k_reset, i)
            return (env_state, reset_pool, i + 1 if refresh else i), ()

        carry = (env_state, reset_pool, jnp.zeros((), jnp.int32))
        return jax.lax.scan(body, carry, jax.random.split(key, iterations))[0][:2]

    run.__name__ = "autoreset_refresh" if refresh else "autoreset"  # names the program in profiles and dumps
    return run


def bare_step_time(env_name: str, backend: str, num_envs: int, iterations: int, population: int = 1) -> float:
    """Seconds per batched step of ``population * num_envs`` envs: ``jit(scan(vmap(env.step)))``."""
    env = make_env(env_name, backend=backend).env
    total = population * num_envs

    def bare(states, key):
        def body(s, k):
            a = jax.random.uniform(k, (total, env.action_size), minval=-1, maxval=1)
            return jax.vmap(env.step)(s, a), ()

        return jax.lax.scan(body, states, jax.random.split(key, iterations))[0]

    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), total))
    return best_time(jax.jit(bare), states, jax.random.PRNGKey(1)) / iterations


PROFILE_PARTS = {"step": "full", "collect": "no_updates", "learn": "updates", "sampling": "sampling"}
"""``zospi_jax.run.bench.time_parts``' parts and this profile's names for them."""


def profile(env_name: str, backend: str, algo: str, num_envs: int, updates_per_step: int, population: int,
            iterations: int, sizes: dict = NETWORKS) -> dict:
    """Per-iteration time of the training step and of its parts, on one filled state.

    ``zospi_jax.run.bench.time_parts`` (what ``zospi bench`` reports), best of two calls after a warm-up:
    ``full`` (its ``step``: act, step, reset, insert, ``updates_per_step`` updates), ``no_updates``
    (``collect``: the same with learning switched off), ``updates`` (``learn``: the updates alone),
    ``sampling`` (replay sampling alone), and ``physics`` (bare ``vmap(env.step)`` on the same number
    of envs). Population members are vmapped."""
    config = Config.from_dict(dict(  # the sizes serve every algorithm; time_parts sizes the replay itself
        env=env_name, backend=backend, algo=algo, num_envs=num_envs, updates_per_step=updates_per_step,
        eval_episodes=1, total_steps=num_envs, eval_every=num_envs, buffer_size=max(sizes["batch_size"], 256),
        **sizes), drop_foreign=True)
    timed_parts = time_parts(config, population=population, iterations=iterations, repeats=2,
                             parts=tuple(PROFILE_PARTS))
    seconds = {PROFILE_PARTS[k]: v for k, v in timed_parts.items()}
    seconds["physics"] = bare_step_time(env_name, backend, num_envs, iterations, population)
    full = seconds["full"]
    return dict(env=env_name, algo=algo, num_envs=num_envs, updates_per_step=updates_per_step,
                population=population, iteration_ms={k: 1e3 * v for k, v in seconds.items()},
                fraction_of_full={k: v / full for k, v in seconds.items() if k != "full"},
                predicted_300k_s=full * 300_000 / num_envs)


def compile_time(env_name: str, backend: str, num_envs: int, sizes: dict = NETWORKS) -> dict:
    config = Config.from_dict(dict(env=env_name, backend=backend, num_envs=num_envs, eval_every=num_envs * 10,
                    total_steps=num_envs * 10, eval_episodes=8, buffer_size=100_000, **sizes))
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    start = time.perf_counter()
    jax.jit(trainer.train_chunk).lower(state, hp).compile()
    return dict(env=env_name, compile_s=time.perf_counter() - start)


def e2e_this_project(steps: int, population: int, backend: str, algo: str = "zospi",
                     time_evaluation: bool = False, env: str = "hopper", sizes: dict = NETWORKS) -> dict:
    """``steps`` env steps of ``env`` (hopper; the maze in tests) with ``algo`` in this project at
    the matched settings, as one ``jit(vmap(make_train))`` call over ``population`` seeds.
    ``time_evaluation`` also times the final greedy evaluation again on its own (``eval_s``: the
    128 episodes of the trained policies, best of two calls after a warm-up), the part of
    ``run_s`` that is not training."""
    config = Config.from_dict(dict(env=env, backend=backend, algo=algo, num_envs=1, total_steps=steps, eval_every=steps,
                    eval_episodes=128, updates_per_step=1, start_steps=min(10_000, steps // 2),
                    actor_lr=3e-4, critic_lr=3e-4, **sizes), drop_foreign=True)
    train = jax.jit(jax.vmap(make_train(config)))
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    hp = jax.tree.map(lambda x: jnp.broadcast_to(x, (population,)), config.hyperparams())
    start = time.perf_counter()
    compiled = train.lower(keys, hp).compile()
    compile_s = time.perf_counter() - start
    run_s, (state, metrics) = timed(compiled, keys, hp)
    row = dict(method=f"{algo} (zospi-jax)", population=population, steps=steps, compile_s=compile_s, run_s=run_s,
               run_s_per_agent=run_s / population, final_return=float(jnp.mean(metrics.eval_return[:, -1])))
    if time_evaluation:
        evaluate = jax.jit(jax.vmap(make_trainer(config).evaluate))
        eval_keys = jax.random.split(jax.random.PRNGKey(1), population)
        row["eval_s"] = best_time(evaluate, state.actor_params, eval_keys, state.obs_stats, repeats=2)
    return row


def e2e_zospi(steps: int, population: int, backend: str, **options) -> dict:
    return e2e_this_project(steps, population, backend, "zospi", **options)


def e2e_td3(steps: int, population: int, backend: str, **options) -> dict:
    """This project's TD3 on the same trainer: beside rejax's TD3 it separates what the framework
    costs from what ZOSPI's candidate scoring costs."""
    return e2e_this_project(steps, population, backend, "td3", **options)


def rejax_td3_class():
    """rejax 0.1.3's TD3 with its network factory overridden: its ``create_agent`` hard-codes
    64x64 swish networks (``hidden_layer_sizes=(64, 64)`` plus our kwargs raises TypeError), so
    matched 256x256 ReLU networks need this one override; the rest is rejax's code."""
    import flax.linen as nn
    import numpy as np
    from rejax import TD3
    from rejax.networks import DeterministicPolicy, QNetwork

    class TD3Matched(TD3):
        @classmethod
        def create_agent(cls, config, env, env_params):
            space = env.action_space(env_params)
            actor = DeterministicPolicy(int(np.prod(space.shape)), (space.low, space.high),
                                        hidden_layer_sizes=(256, 256), activation=nn.relu)
            return {"actor": actor, "critic": QNetwork(hidden_layer_sizes=(256, 256), activation=nn.relu)}

    return TD3Matched


def e2e_rejax_td3(steps: int, population: int, backend: str, time_evaluation: bool = False) -> dict:
    """rejax's TD3 at the matched settings. ``time_evaluation`` is accepted for a uniform call and
    has no effect: rejax's ``train`` runs its evaluations inside, where they cannot be timed apart."""
    del time_evaluation
    try:
        td3 = rejax_td3_class()
    except ImportError as error:  # say why, loudly: a silent skip hides a missing wheel
        reason = f"{type(error).__name__}: {error}"
        print(f"td3 (rejax) skipped: rejax could not be imported ({reason})", file=sys.stderr, flush=True)
        return dict(method="td3 (rejax)", population=population, steps=steps, skipped=reason)
    algo = td3.create(env="brax/hopper", env_params={"backend": backend}, num_envs=1, total_timesteps=steps,
                      eval_freq=steps, batch_size=256, buffer_size=steps, fill_buffer=min(10_000, steps // 2),
                      policy_delay=2, exploration_noise=0.1)
    train = jax.jit(jax.vmap(algo.train))
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    start = time.perf_counter()
    compiled = train.lower(keys).compile()
    compile_s = time.perf_counter() - start
    run_s, (_, returns) = timed(compiled, keys)
    return dict(method="td3 (rejax)", population=population, steps=steps, compile_s=compile_s, run_s=run_s,
                run_s_per_agent=run_s / population, final_return=float(jnp.mean(returns[1][..., -1, :])))


E2E_METHODS = {"zospi": e2e_zospi, "td3": e2e_td3, "rejax": e2e_rejax_td3}


def e2e_comparisons(rows: list[dict]) -> list[dict]:
    """Per population and step budget with both sides timed: ZOSPI's per-agent run time over rejax
    TD3's (the target: at most 1, i.e. this project's ZOSPI trains hopper faster per agent), and, where
    this project's TD3 ran too, its time over rejax TD3's (the framework alone: same algorithm)."""
    done = {(r["population"], r["steps"], r["method"]): r for r in rows if "skipped" not in r}
    out = []
    for (population, steps, method), ours in done.items():
        peer = done.get((population, steps, "td3 (rejax)"))
        if method == "zospi (zospi-jax)" and peer is not None:
            ratio = ours["run_s_per_agent"] / peer["run_s_per_agent"]
            row = dict(population=population, steps=steps, zospi_over_rejax_time=ratio, target_met=ratio <= 1.0)
            td3 = done.get((population, steps, "td3 (zospi-jax)"))
            if td3 is not None:
                row["td3_over_rejax_time"] = td3["run_s_per_agent"] / peer["run_s_per_agent"]
            out.append(row)
    return out


PROG = "experiments.bench"
PARTS = ("overhead", "compile", "e2e", "profile")


@dataclass(frozen=True)
class Args:
    """The training-step benchmarks' settings (every field a flag: --envs, --num-envs, --skip ...)."""

    envs: tuple[Literal[tuple(env_names())], ...] = ("hopper",)
    """Tasks of the overhead, compile and profile parts (brax tasks; four_solution_maze in tests)."""
    backend: Literal[BRAX_BACKENDS] = "mjx"
    """Physics backend of the brax tasks."""
    num_envs: tuple[int, ...] = (1024,)
    """Envs per overhead row (one row per width); the compile part uses the first."""
    iterations: int = 50
    """Vectorised steps per compiled scan of the overhead and profile parts."""
    overhead_parts: bool = False
    """Also split the overhead: the auto-reset env step with and without the pool redraw (two more
    compiles per row)."""
    skip: tuple[Literal[PARTS], ...] = ()
    """Parts not to run."""
    e2e_steps: int = 20_000
    """Env steps of hopper per agent in the end-to-end part."""
    e2e_population: tuple[int, ...] = (1, 64)
    """Agents vmapped in one end-to-end call (one row per size and method)."""
    e2e_methods: tuple[Literal[tuple(E2E_METHODS)], ...] = tuple(E2E_METHODS)
    """Which side(s) of the end-to-end comparison to run."""
    e2e_time_evaluation: bool = False
    """Also time this project's final evaluation on its own (eval_s; rejax's is not separable)."""
    profile_algos: tuple[Literal[algorithm_names()], ...] = ("zospi", "td3")
    """Algorithms profiled."""
    profile_envs: int = 8
    """Envs per agent in the profile (8, the 8-env locomotion table's width;
    experiments/locomotion.py's default is 40)."""
    profile_updates: int | None = None
    """Updates per profiled iteration (default: one per interaction, as many as --profile-envs)."""
    profile_population: int = 5
    """Seeds vmapped in the profile (the table's 5)."""
    small: bool = False
    """Tiny networks and batches (tests)."""
    out: Path | None = None
    """The JSON report, rewritten after every row (none when not given)."""


def check_args(args: Args) -> None:
    """Raises ``ScriptError`` naming the first flag whose value cannot run."""
    for name in ("envs", "e2e_methods", "profile_algos"):
        if not getattr(args, name):
            raise ScriptError(f"--{name.replace('_', '-')} needs at least one value")
    require_positive(args, "num_envs", "iterations", "e2e_steps", "e2e_population", "profile_envs",
                     "profile_population")
    if args.profile_updates is not None:
        require_positive(args, "profile_updates")


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, prog=PROG, description=__doc__)
    with exit_on_script_error(PROG):
        check_args(args)
    return benchmark(args)


def benchmark(args: Args) -> int:
    """Runs the parts ``args`` asks for, writes ``args.out`` after every row and prints the table."""
    sizes = SMALL_NETWORKS if args.small else NETWORKS
    results: dict = {**report_head(args), "overhead": [], "compile": [], "e2e": [], "profile": []}

    def save():
        if args.out:
            write_json(args.out, results)

    for env_name in args.envs:
        if "overhead" not in args.skip:
            for n in args.num_envs:
                def emit(row):
                    if not any(r is row for r in results["overhead"]):
                        results["overhead"].append(row)
                    print(json.dumps(row), flush=True)
                    save()

                overhead_rows(env_name, n, args.iterations, args.backend, sizes, parts=args.overhead_parts,
                              emit=emit)
        if "compile" not in args.skip:
            results["compile"].append(compile_time(env_name, args.backend, args.num_envs[0], sizes))
            print(json.dumps(results["compile"][-1]), flush=True)
            save()
        if "profile" not in args.skip:
            for algo in args.profile_algos:
                updates = args.profile_updates or args.profile_envs
                results["profile"].append(profile(env_name, args.backend, algo, args.profile_envs, updates,
                                                  args.profile_population, args.iterations, sizes))
                print(json.dumps(results["profile"][-1]), flush=True)
                save()
    if "e2e" not in args.skip:
        for population in args.e2e_population:
            for method in args.e2e_methods:
                results["e2e"].append(E2E_METHODS[method](args.e2e_steps, population, args.backend,
                                                          time_evaluation=args.e2e_time_evaluation))
                print(json.dumps(results["e2e"][-1]), flush=True)
                results["e2e_comparison"] = e2e_comparisons(results["e2e"])
                save()

    v = results["versions"]
    print(f"\ndevice: {v['device']}  jax {v['jax']}  brax {v['brax']}  mujoco {v['mujoco']}  backend {args.backend}")
    for r in results["overhead"]:
        print(f"overhead  {r['env']:>12} envs={r['num_envs']:>5}  "
              f"train step {r['train_step_env_steps_per_s']:>11.0f} "
              f"steps/s  bare {r['bare_env_steps_per_s']:>11.0f} steps/s  ratio {r['overhead_ratio']:.3f} "
              f"({r['added_ms_per_step']:+.3f} ms/step)"
              + ("" if r["target_met"] is None else
                 f"  target <= {OVERHEAD_TARGET:.2f}: {'met' if r['target_met'] else 'MISSED'}")
              + (f"  ({r['cond_remainder']} of {args.iterations} iterations the cond way)"
                 if r.get("cond_remainder") else ""))
        if "step_ms" in r:
            ms = r["step_ms"]
            print(f"          {'':>12} ms/step: physics {ms['physics']:.3f}, + reset-pool select "
                  f"{ms['autoreset'] - ms['physics']:+.3f}, + pool redraw {ms['autoreset_refresh'] - ms['autoreset']:+.3f}, "
                  f"+ acting/insert/bookkeeping {ms['train_step'] - ms['autoreset_refresh']:+.3f} "
                  f"= training step {ms['train_step']:.3f}")
            print(f"          {'':>12} one pool draw alone: {r['pool_draw_ms']:.3f} ms, every {r['reset_refresh']} "
                  f"steps = {r['pool_draw_ms'] / r['reset_refresh']:.3f} ms/step")
    for r in results["compile"]:
        print(f"compile   {r['env']:>12}  {r['compile_s']:.1f} s")
    for r in results["profile"]:
        f = r["fraction_of_full"]
        print(f"profile   {r['env']:>12} {r['algo']:>6} {r['num_envs']} envs x{r['population']} "
              f"{r['updates_per_step']} upd/iter: {r['iteration_ms']['full']:.2f} ms/iter = physics {f['physics']:.0%}, "
              f"acting+insert {f['no_updates'] - f['physics']:.0%}, updates {f['updates']:.0%} "
              f"(sampling {f['sampling']:.0%}); 300k steps ~{r['predicted_300k_s']:.0f} s")
    for r in results["e2e"]:
        if "skipped" in r:
            print(f"e2e       {r['method']:>18} pop={r['population']:>3} skipped: {r['skipped']}")
            continue
        print(f"e2e       {r['method']:>18} pop={r['population']:>3} {r['steps']} steps  run {r['run_s']:.1f} s "
              f"({r['run_s_per_agent']:.2f} s/agent)  compile {r['compile_s']:.1f} s  return {r['final_return']:.0f}"
              + (f"  (evaluation alone {r['eval_s']:.1f} s)" if "eval_s" in r else ""))
    for c in results.get("e2e_comparison", []):
        print(f"e2e       ZOSPI/rejax TD3 time per agent, pop={c['population']:>3} {c['steps']} steps: "
              f"{c['zospi_over_rejax_time']:.2f} (target <= 1: {'met' if c['target_met'] else 'MISSED'})"
              + (f"; this project's TD3/rejax TD3: {c['td3_over_rejax_time']:.2f}"
                 if "td3_over_rejax_time" in c else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
