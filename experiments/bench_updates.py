"""Jitted update throughput: updates/s of the ZOSPI update and of the TD3 update, side by side.

One run measures every setting on the same device, so the ratios are meaningful:

    python -m experiments.bench_updates                        # CPU default: batch 256, 101 candidates
    python -m experiments.bench_updates --batch 25 256 1024 --candidates 11 101 1001 \
        --population 1 64 --precision default highest --out bench_updates.json

For each (precision, population, batch, candidates) it times ``repeats`` compiled calls of a
``lax.scan`` over ``updates`` gradient updates (ZOSPI: critic step + zeroth-order actor step
every update; TD3: critic step every update, actor and targets every 2nd), after a warm-up
call, on a replay buffer filled with random maze transitions. The table (printed last) gives
updates/s per agent and the ZOSPI/TD3 time ratio.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp


from zospi_jax import Config
from zospi_jax.algorithms import Transition
from zospi_jax.replay import make_replay
from zospi_jax.provenance import versions
from zospi_jax.training import make_trainer, trainer_population_axes


def filled_state(trainer, key, fill: int):
    """A training state whose replay holds ``fill`` random transitions."""
    config = trainer.config
    state = trainer.init(key, config.hyperparams())
    obs_size, action_size = trainer.env_info.observation_size, trainer.env_info.env.action_size
    k1, k2, k3, k4 = jax.random.split(key, 4)
    batch = Transition(
        obs=jax.random.uniform(k1, (fill, obs_size), minval=-1, maxval=1),
        action=jax.random.uniform(k2, (fill, action_size), minval=-1, maxval=1),
        reward=jax.random.normal(k3, (fill,)),
        next_obs=jax.random.uniform(k4, (fill, obs_size), minval=-1, maxval=1),
        terminated=jnp.zeros((fill,)),
    )
    return state.replace(replay=make_replay(config).add(state.replay, batch))


def bench_config(algo: str, batch: int, candidates: int, hidden: int, score_dtype: str = "float32") -> Config:
    n_global = (candidates - 1) // 2
    return Config(algo=algo, batch_size=batch, n_local=candidates - 1 - n_global, n_global=n_global,
                  actor_hidden=(hidden, hidden), critic_hidden=(hidden, hidden), buffer_size=4096,
                  total_steps=4096, num_envs=8, eval_every=4096, score_dtype=score_dtype)


def time_scoring(batch: int, candidates: int, updates: int, repeats: int, hidden: int, score_dtype: str) -> float:
    """Seconds per zeroth-order target computation alone (sample, score B x C rows, argmax)."""
    config = bench_config("zospi", batch, candidates, hidden, score_dtype)
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = trainer.init(jax.random.PRNGKey(0), hp)
    actor_loss = trainer.spec.make_actor_loss(trainer.nets, config)
    obs_size = trainer.env_info.observation_size

    def many(key):
        def body(carry, k):
            obs = jax.random.uniform(k, (batch, obs_size), minval=-1, maxval=1)
            loss, best_q = actor_loss(state.actor_params, state.critic_params, obs, k, hp)
            return carry + loss + best_q, None

        return jax.lax.scan(body, 0.0, jax.random.split(key, updates))[0]

    run = jax.jit(many)
    jax.block_until_ready(run(jax.random.PRNGKey(1)))
    start = time.perf_counter()
    for r in range(repeats):
        out = run(jax.random.PRNGKey(r))
    jax.block_until_ready(out)
    return (time.perf_counter() - start) / (repeats * updates)


def time_updates(algo: str, batch: int, candidates: int, population: int, updates: int, repeats: int,
                 hidden: int, score_dtype: str = "float32") -> float:
    """Seconds per update per agent (population members run vmapped in one call)."""
    config = bench_config(algo, batch, candidates, hidden, score_dtype)
    trainer = make_trainer(config)
    hp = config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    # Shared step counters keep TD3's delayed-actor cond a cond under vmap (population_axes).
    axes = trainer_population_axes(trainer, hp)
    states = jax.jit(jax.vmap(lambda k: filled_state(trainer, k, 4096), out_axes=axes))(keys)

    def many(state, key):
        state, losses = jax.lax.scan(lambda s, k: trainer.update(s, k, hp), state, jax.random.split(key, updates))
        return state, losses[-1]

    run = jax.jit(jax.vmap(many, in_axes=(axes, 0), out_axes=(axes, 0)))
    states, out = run(states, keys)
    jax.block_until_ready(out)
    start = time.perf_counter()
    for _ in range(repeats):
        states, out = run(states, keys)
    jax.block_until_ready(out)
    return (time.perf_counter() - start) / (repeats * updates * population)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, nargs="+", default=[256])
    parser.add_argument("--candidates", type=int, nargs="+", default=[101],
                        help="candidates per state (1 current + local + global)")
    parser.add_argument("--population", type=int, nargs="+", default=[1])
    parser.add_argument("--precision", nargs="+", default=["default"], choices=["default", "high", "highest"])
    parser.add_argument("--score-dtype", nargs="+", default=["float32"], choices=["float32", "bfloat16"],
                        help="Config.score_dtype of the ZOSPI runs (TD3 has no scoring pass)")
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--updates", type=int, default=50, help="updates per compiled call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)

    rows = []
    for precision in args.precision:
        with jax.default_matmul_precision(precision):
            for population in args.population:
                for batch in args.batch:
                    td3 = time_updates("td3", batch, 2, population, args.updates, args.repeats, args.hidden)
                    for candidates in args.candidates:
                        for score_dtype in args.score_dtype:
                            zospi = time_updates("zospi", batch, candidates, population, args.updates,
                                                 args.repeats, args.hidden, score_dtype)
                            scoring = (time_scoring(batch, candidates, args.updates, args.repeats, args.hidden,
                                                    score_dtype) if population == 1 else float("nan"))
                            row = dict(precision=precision, population=population, batch=batch,
                                       candidates=candidates, score_dtype=score_dtype,
                                       zospi_updates_per_s=1.0 / zospi, td3_updates_per_s=1.0 / td3,
                                       zospi_over_td3_time=zospi / td3, scoring_fraction=scoring / zospi)
                            rows.append(row)
                            print(json.dumps(row), flush=True)
    info = versions()
    if args.out:
        args.out.write_text(json.dumps({"versions": info, "hidden": args.hidden, "rows": rows}, indent=2))
    print(f"\ndevice: {info['device']}  jax {info['jax']}  networks {args.hidden}x{args.hidden}  "
          f"(updates/s per agent; TD3 steps its actor every 2nd update, ZOSPI every update)")
    print("(scoring = the zeroth-order actor loss alone, as a share of the ZOSPI update; population 1 only)")
    print(f"{'precision':>9} {'pop':>4} {'batch':>5} {'cands':>5} {'dtype':>8} {'ZOSPI upd/s':>12} "
          f"{'TD3 upd/s':>10} {'ZOSPI/TD3 time':>15} {'scoring share':>13}")
    for r in rows:
        print(f"{r['precision']:>9} {r['population']:>4} {r['batch']:>5} {r['candidates']:>5} {r['score_dtype']:>8} "
              f"{r['zospi_updates_per_s']:>12.1f} {r['td3_updates_per_s']:>10.1f} {r['zospi_over_td3_time']:>15.2f} "
              f"{r['scoring_fraction']:>13.2f}")
    for r in rows:
        if (r["population"], r["batch"], r["candidates"]) == (1, 256, 101):
            verdict = "met" if r["zospi_over_td3_time"] <= 1.5 else "MISSED"
            print(f"target ZOSPI/TD3 <= 1.5x at batch 256, 101 candidates ({r['precision']}, {r['score_dtype']}): "
                  f"{r['zospi_over_td3_time']:.2f}x {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
