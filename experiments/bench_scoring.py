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

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import tyro

from experiments.common import (ScriptError, exit_on_script_error, markdown_table, report_head,
                                require_positive, write_json)
from zospi_jax.run.bench import best_time
from zospi_jax.core.networks import Critic, init_critics, low_precision_hidden, score_candidates

PROG = "experiments.bench_scoring"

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

        many.__name__ = name  # names the program in profiles and dumps
        row[f"{name}_ms"] = 1e3 * best_time(jax.jit(many), jax.random.PRNGKey(1), repeats=repeats) / calls
    row["repeated_over_split"] = row["repeated_ms"] / row["split_ms"]
    return row


@dataclass(frozen=True)
class Args:
    """The scoring benchmark's settings (every field a flag: --tasks, --batch, --dtype ...)."""

    tasks: tuple[Literal[tuple(SIZES)], ...] = tuple(SIZES)
    """Tasks whose observation and action sizes are scored."""
    batch: int = 256
    """States per scoring."""
    candidates: int = 101
    """Candidate actions per state."""
    hidden: int = 256
    """Width of both hidden layers of the critic."""
    dtype: tuple[Literal["float32", "bfloat16"], ...] = ("float32",)
    """Dtypes of the scoring pass (Config.score_dtype)."""
    calls: int = 20
    """Scorings per compiled call."""
    repeats: int = 3
    """Timed calls after a warm-up call; the fastest is reported."""
    out: Path | None = None
    """The JSON report, rewritten after every row (none when not given)."""


def check_args(args: Args) -> None:
    """Raises ``ScriptError`` naming the first flag whose value cannot run."""
    for name in ("tasks", "dtype"):
        if not getattr(args, name):
            raise ScriptError(f"--{name} needs at least one value")
    require_positive(args, "batch", "candidates", "hidden", "calls", "repeats")


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, prog=PROG, description=__doc__)
    with exit_on_script_error(PROG):
        check_args(args)
    report = {**report_head(args), "rows": []}
    for dtype in args.dtype:
        for task in args.tasks:
            row = {"task": task, **time_scoring(*SIZES[task], args.batch, args.candidates, args.hidden, args.calls,
                                                args.repeats, dtype)}
            report["rows"].append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                write_json(args.out, report)
    print(f"\ndevice: {report['versions']['device']}  jax {report['versions']['jax']}  batch {args.batch}  "
          f"candidates {args.candidates}  hidden {args.hidden}x{args.hidden}")
    print(markdown_table(["task", "obs", "act", "dtype", "repeated ms", "split ms", "repeated/split"],
                         [[r["task"], r["obs_size"], r["action_size"], r["dtype"], f"{r['repeated_ms']:.3f}",
                           f"{r['split_ms']:.3f}", f"{r['repeated_over_split']:.2f}"] for r in report["rows"]]), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
