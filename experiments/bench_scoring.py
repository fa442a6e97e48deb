"""Candidate scoring, the hot spot of a ZOSPI update: the split first layer against the plain critic.

    python -m experiments.bench_scoring --out scoring.json

For each task's observation/action sizes (brax: hopper 11/3, walker2d and halfcheetah 17/6, ant
27/8, humanoid 244/17; the maze 2/2), times, side by side in one process, the two ways to score
``batch x candidates`` (state, action) pairs with one critic member:

- repeated: every state repeated once per candidate and the critic applied to the
  concatenation (``Critic.apply`` on [B * C, O + A]: how the scoring ran before);
- split: ``networks.score_candidates`` (the first layer's observation half once per state).

Each is a compiled ``lax.scan`` of ``--calls`` scorings (fresh inputs per call, the argmax's
input kept live), best of ``--repeats``; prints ms per scoring and the ratio repeated/split.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp


from zospi_jax.networks import Critic, init_critics, low_precision_hidden, score_candidates
from zospi_jax.provenance import versions

SIZES = {"maze": (2, 2), "hopper": (11, 3), "walker2d": (17, 6), "ant": (27, 8), "humanoid": (244, 17)}


def time_scoring(obs_size: int, action_size: int, batch: int, candidates: int, hidden: int, calls: int,
                 repeats: int, dtype: str) -> dict:
    critic = Critic((hidden, hidden))
    params = init_critics(critic, jax.random.PRNGKey(0), 1, jnp.zeros(obs_size), jnp.zeros(action_size))

    def repeated(key):
        obs, cands = inputs(key)
        flat = jnp.broadcast_to(obs[:, None], (batch, candidates, obs_size)).reshape(-1, obs_size)
        scored = params if jnp.dtype(dtype) == jnp.float32 else low_precision_hidden(params, dtype)
        member = jax.tree.map(lambda p: p[0], scored)
        q = critic.apply(member, flat.astype(dtype), cands.reshape(-1, action_size).astype(dtype))
        return q.astype(jnp.float32).reshape(batch, candidates)

    def split(key):
        obs, cands = inputs(key)
        return score_candidates(dtype, params, obs, cands)[0]

    def inputs(key):
        k1, k2 = jax.random.split(key)
        return (jax.random.normal(k1, (batch, obs_size)),
                jax.random.uniform(k2, (batch, candidates, action_size), minval=-1, maxval=1))

    row = dict(obs_size=obs_size, action_size=action_size, batch=batch, candidates=candidates, hidden=hidden,
               dtype=dtype)
    for name, score in (("repeated", repeated), ("split", split)):
        def many(key, score=score):
            def body(total, k):
                return total + jnp.sum(jnp.argmax(score(k), axis=1)), None
            return jax.lax.scan(body, jnp.int32(0), jax.random.split(key, calls))[0]

        compiled = jax.jit(many).lower(jax.random.PRNGKey(1)).compile()
        compiled(jax.random.PRNGKey(1)).block_until_ready()
        best = float("inf")
        for r in range(repeats):
            start = time.perf_counter()
            compiled(jax.random.PRNGKey(2 + r)).block_until_ready()
            best = min(best, time.perf_counter() - start)
        row[f"{name}_ms"] = 1e3 * best / calls
    row["repeated_over_split"] = row["repeated_ms"] / row["split_ms"]
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--candidates", type=int, default=101)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--dtype", nargs="+", default=["float32"], choices=["float32", "bfloat16"])
    parser.add_argument("--calls", type=int, default=20, help="scorings per compiled call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    report = {"versions": versions(), "rows": []}
    for dtype in args.dtype:
        for task in args.tasks:
            row = {"task": task, **time_scoring(*SIZES[task], args.batch, args.candidates, args.hidden, args.calls,
                                                args.repeats, dtype)}
            report["rows"].append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                args.out.write_text(json.dumps(report, indent=2))
    print(f"\ndevice: {report['versions']['device']}  jax {report['versions']['jax']}  batch {args.batch}  "
          f"candidates {args.candidates}  hidden {args.hidden}x{args.hidden}")
    print("| task | obs | act | dtype | repeated ms | split ms | repeated/split |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in report["rows"]:
        print(f"| {r['task']} | {r['obs_size']} | {r['action_size']} | {r['dtype']} | {r['repeated_ms']:.3f} | "
              f"{r['split_ms']:.3f} | {r['repeated_over_split']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
