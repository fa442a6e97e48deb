"""Training-step benchmarks on brax tasks, one run on one device, a table printed last.

    python experiments/bench.py --envs hopper --num-envs 1024 --e2e-steps 50000 --out bench.json

Measures, side by side in one process:
1. overhead: env-steps/s of this project's training step with updates switched off (warm-up
   branch only: act, step, auto-reset, replay insert) against bare ``jit(scan(vmap(env.step)))``
   on the same env and batch, both timed as one compiled ``lax.scan`` of ``--iterations``
   steps after a warm-up call (``Trainer.iterate``: no evaluation inside).
2. compile: first-call (trace + compile) time of the full training chunk per env.
3. end to end: wall time of ``--e2e-steps`` env steps of hopper with ZOSPI (this project) and
   TD3 (rejax, if installed) at matched settings: 1 env, batch 256, one update per env step,
   256x256 networks, 10k random steps first, 128 greedy evaluation episodes (rejax evaluates
   before training too); population 1
   and ``--e2e-population`` agents vmapped in one call.
Update throughput (ZOSPI vs TD3 updates/s) is ``experiments/bench_updates.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs import make_env  # noqa: E402
from zospi_jax import Config  # noqa: E402
from zospi_jax.runner import versions  # noqa: E402
from zospi_jax.training import make_train, make_trainer  # noqa: E402


def _timed(fn, *args):
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - start, out


def overhead(env_name: str, num_envs: int, iterations: int, backend: str) -> dict:
    """Env-steps/s of the training step with no updates vs bare batched env stepping."""
    config = Config(env=env_name, backend=backend, num_envs=num_envs, eval_every=num_envs, total_steps=num_envs,
                    start_steps=10**9, eval_episodes=1, batch_size=256,
                    buffer_size=max(num_envs * (iterations + 1), 256))
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    steps = jax.jit(lambda s: trainer.iterate(s, hp, iterations)[0])
    _timed(steps, state)
    train_time, _ = _timed(steps, state)
    train_iter = train_time / iterations

    env = make_env(env_name, backend=backend).env
    action_size = env.action_size

    def bare(states, key):
        def body(s, k):
            a = jax.random.uniform(k, (num_envs, action_size), minval=-1, maxval=1)
            return jax.vmap(env.step)(s, a), ()

        return jax.lax.scan(body, states, jax.random.split(key, iterations))[0]

    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    bare_jit = jax.jit(bare)
    _timed(bare_jit, states, jax.random.PRNGKey(1))
    bare_time, _ = _timed(bare_jit, states, jax.random.PRNGKey(1))
    bare_iter = bare_time / iterations
    return dict(env=env_name, num_envs=num_envs, train_step_env_steps_per_s=num_envs / train_iter,
                bare_env_steps_per_s=num_envs / bare_iter, overhead_ratio=train_iter / bare_iter)


def compile_time(env_name: str, backend: str, num_envs: int) -> dict:
    config = Config(env=env_name, backend=backend, num_envs=num_envs, eval_every=num_envs * 10,
                    total_steps=num_envs * 10, eval_episodes=8, batch_size=256, actor_hidden=(256, 256),
                    critic_hidden=(256, 256), buffer_size=100_000)
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    start = time.perf_counter()
    jax.jit(trainer.train_chunk).lower(state, hp).compile()
    return dict(env=env_name, compile_s=time.perf_counter() - start)


def e2e_zospi(steps: int, population: int, backend: str) -> dict:
    config = Config(env="hopper", backend=backend, algo="zospi", num_envs=1, total_steps=steps, eval_every=steps,
                    eval_episodes=128, batch_size=256, updates_per_step=1, start_steps=min(10_000, steps // 2),
                    actor_hidden=(256, 256), critic_hidden=(256, 256), actor_lr=3e-4, critic_lr=3e-4)
    train = jax.jit(jax.vmap(make_train(config)))
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    hp = jax.tree.map(lambda x: jnp.broadcast_to(x, (population,)), config.hyperparams())
    start = time.perf_counter()
    compiled = train.lower(keys, hp).compile()
    compile_s = time.perf_counter() - start
    run_s, (_, metrics) = _timed(compiled, keys, hp)
    return dict(method="zospi (zospi-jax)", population=population, steps=steps, compile_s=compile_s, run_s=run_s,
                run_s_per_agent=run_s / population, final_return=float(jnp.mean(metrics.eval_return[:, -1])))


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


def e2e_rejax_td3(steps: int, population: int, backend: str) -> dict | None:
    try:
        td3 = rejax_td3_class()
    except ImportError:
        return None
    algo = td3.create(env="brax/hopper", env_params={"backend": backend}, num_envs=1, total_timesteps=steps,
                      eval_freq=steps, batch_size=256, buffer_size=steps, fill_buffer=min(10_000, steps // 2),
                      policy_delay=2, exploration_noise=0.1)
    train = jax.jit(jax.vmap(algo.train))
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    start = time.perf_counter()
    compiled = train.lower(keys).compile()
    compile_s = time.perf_counter() - start
    run_s, (_, returns) = _timed(compiled, keys)
    return dict(method="td3 (rejax)", population=population, steps=steps, compile_s=compile_s, run_s=run_s,
                run_s_per_agent=run_s / population, final_return=float(jnp.mean(returns[1][..., -1, :])))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["hopper"])
    parser.add_argument("--backend", default="mjx")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1024])
    parser.add_argument("--iterations", type=int, default=50)
    parser.add_argument("--skip", nargs="*", default=[], choices=["overhead", "compile", "e2e"])
    parser.add_argument("--e2e-steps", type=int, default=20_000)
    parser.add_argument("--e2e-population", type=int, nargs="+", default=[1, 64])
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    results: dict = {"versions": versions(), "overhead": [], "compile": [], "e2e": []}

    def save():
        if args.out:
            args.out.write_text(json.dumps(results, indent=2))

    for env_name in args.envs:
        if "overhead" not in args.skip:
            for n in args.num_envs:
                results["overhead"].append(overhead(env_name, n, args.iterations, args.backend))
                print(json.dumps(results["overhead"][-1]), flush=True)
                save()
        if "compile" not in args.skip:
            results["compile"].append(compile_time(env_name, args.backend, args.num_envs[0]))
            print(json.dumps(results["compile"][-1]), flush=True)
            save()
    if "e2e" not in args.skip:
        for population in args.e2e_population:
            for fn in (e2e_zospi, e2e_rejax_td3):
                row = fn(args.e2e_steps, population, args.backend)
                if row is not None:
                    results["e2e"].append(row)
                    print(json.dumps(row), flush=True)
                    save()

    v = results["versions"]
    print(f"\ndevice: {v['device']}  jax {v['jax']}  brax {v['brax']}  mujoco {v['mujoco']}  backend {args.backend}")
    for r in results["overhead"]:
        print(f"overhead  {r['env']:>12} envs={r['num_envs']:>5}  train step {r['train_step_env_steps_per_s']:>11.0f} "
              f"steps/s  bare {r['bare_env_steps_per_s']:>11.0f} steps/s  ratio {r['overhead_ratio']:.3f}")
    for r in results["compile"]:
        print(f"compile   {r['env']:>12}  {r['compile_s']:.1f} s")
    for r in results["e2e"]:
        print(f"e2e       {r['method']:>18} pop={r['population']:>3} {r['steps']} steps  run {r['run_s']:.1f} s "
              f"({r['run_s_per_agent']:.2f} s/agent)  compile {r['compile_s']:.1f} s  return {r['final_return']:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
