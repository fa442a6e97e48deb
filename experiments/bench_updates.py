"""Jitted update throughput: updates/s of the ZOSPI update and of the TD3 update, side by side.

One run measures every setting on the same device, so the ratios are meaningful:

    python -m experiments.bench_updates                        # CPU default: batch 256, 101 candidates
    python -m experiments.bench_updates --batch 25 256 1024 --candidates 11 101 1001 \
        --population 1 64 --precision default highest --out bench_updates.json

For each (precision, population, batch, candidates) it times, through ``zospi_jax.run.bench.time_parts``
(what ``zospi bench`` reports as ``learn``), a compiled ``lax.scan`` over ``updates`` gradient
updates (ZOSPI: critic step + zeroth-order actor step every update; TD3: critic step every update,
actor and targets every 2nd), the fastest of ``repeats`` calls after a warm-up call, on the maze's
replay filled by the training step. The table (printed last) gives
updates/s per agent and the ZOSPI/TD3 time ratio; rows at population 1, batch 256 and 101
candidates also say whether the ratio meets ``TARGET`` (``target_met``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import tyro

from experiments.common import ScriptError, exit_on_script_error, report_head, require_positive, write_json
from zospi_jax import Config
from zospi_jax.run.bench import time_parts

PROG = "experiments.bench_updates"
TARGET = 1.5
"""ZOSPI's update may take at most this many times TD3's at batch 256 and 101 candidates."""
TARGET_SETTING = (1, 256, 101)
"""(population, batch, candidates) of the target."""


def bench_config(algo: str, batch: int, candidates: int, hidden: int, score_dtype: str = "float32",
                 diagnostics: bool = True, updates: int = 50) -> Config:
    """The maze config of one setting: ``updates`` updates per vectorised step, so that one timed
    iteration of ``zospi_jax.run.bench.time_parts`` is ``updates`` updates."""
    n_global = (candidates - 1) // 2
    return Config.from_dict(dict(algo=algo, batch_size=batch, n_local=candidates - 1 - n_global, n_global=n_global,
                  actor_hidden=(hidden, hidden), critic_hidden=(hidden, hidden), buffer_size=4096,
                  total_steps=4096, num_envs=8, eval_every=4096, score_dtype=score_dtype, diagnostics=diagnostics,
                  updates_per_step=updates), drop_foreign=True)


def time_scoring(batch: int, candidates: int, updates: int, repeats: int, hidden: int, score_dtype: str) -> float:
    """Seconds per zeroth-order actor loss alone (sample a batch, score B x C rows, argmax, the
    regression), forward: ``time_parts``' ``scoring`` part."""
    config = bench_config("zospi", batch, candidates, hidden, score_dtype, updates=updates)
    seconds = time_parts(config, iterations=1, repeats=repeats, parts=("scoring",), clock=time.perf_counter)
    return seconds["scoring"] / updates


def time_updates(algo: str, batch: int, candidates: int, population: int, updates: int, repeats: int,
                 hidden: int, score_dtype: str = "float32", diagnostics: bool = True) -> float:
    """Seconds per update per agent (population members run vmapped in one call; shared step
    counters keep TD3's delayed-actor cond a cond): ``time_parts``' ``learn`` part, the updates
    alone on a replay filled by the training step itself. The algorithm's diagnostics are
    computed unless ``diagnostics`` is off."""
    config = bench_config(algo, batch, candidates, hidden, score_dtype, diagnostics, updates)
    seconds = time_parts(config, population=population, iterations=1, repeats=repeats, parts=("learn",),
                         clock=time.perf_counter)
    return seconds["learn"] / (updates * population)


@dataclass(frozen=True)
class Args:
    """The update benchmark's settings (every field a flag: --batch, --candidates, --population ...)."""

    batch: tuple[int, ...] = (256,)
    """Replay batch sizes."""
    candidates: tuple[int, ...] = (101,)
    """Candidates per state (1 current + local + global), at least 2."""
    population: tuple[int, ...] = (1,)
    """Agents vmapped in one call."""
    precision: tuple[Literal["default", "high", "highest"], ...] = ("default",)
    """jax_default_matmul_precision of the runs."""
    score_dtype: tuple[Literal["float32", "bfloat16"], ...] = ("float32",)
    """Config.score_dtype of the ZOSPI runs (TD3 has no scoring pass)."""
    hidden: int = 256
    """Width of both hidden layers of actor and critic."""
    updates: int = 50
    """Updates per compiled call."""
    repeats: int = 3
    """Timed calls per setting, after a warm-up call (the fastest is reported)."""
    diagnostics_cost: bool = False
    """Also time the ZOSPI update with ``diagnostics=False`` beside it (population 1), and report
    the diagnostics' share of the update."""
    out: Path | None = None
    """The JSON report (none when not given)."""


def check_args(args: Args) -> None:
    """Raises ``ScriptError`` naming the first flag whose value cannot run."""
    require_positive(args, "batch", "candidates", "population", "hidden", "updates", "repeats")
    for name in ("precision", "score_dtype"):
        if not getattr(args, name):
            raise ScriptError(f"--{name.replace('_', '-')} needs at least one value")
    if min(args.candidates) < 2:
        raise ScriptError(f"--candidates must be at least 2 (the current action and one more), got {min(args.candidates)}")


def measure(args: Args) -> list[dict]:
    """One row per (precision, population, batch, candidates, score dtype), each printed as timed."""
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
                            if args.diagnostics_cost and population == 1:
                                bare = time_updates("zospi", batch, candidates, population, args.updates,
                                                    args.repeats, args.hidden, score_dtype, diagnostics=False)
                                again = time_updates("zospi", batch, candidates, population, args.updates,
                                                     args.repeats, args.hidden, score_dtype)
                                diagnostics_cost = (zospi + again) / (2 * bare) - 1.0
                            else:
                                diagnostics_cost = float("nan")
                            row = dict(precision=precision, population=population, batch=batch,
                                       candidates=candidates, score_dtype=score_dtype,
                                       zospi_updates_per_s=1.0 / zospi, td3_updates_per_s=1.0 / td3,
                                       zospi_over_td3_time=zospi / td3, scoring_fraction=scoring / zospi,
                                       diagnostics_cost=diagnostics_cost,
                                       target_met=(bool(zospi / td3 <= TARGET)
                                                   if (population, batch, candidates) == TARGET_SETTING else None))
                            rows.append(row)
                            print(json.dumps(row), flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, prog=PROG, description=__doc__)
    with exit_on_script_error(PROG):
        check_args(args)
    report = {**report_head(args), "hidden": args.hidden}
    report["rows"] = rows = measure(args)
    if args.out:
        write_json(args.out, report)
    print(f"\ndevice: {report['versions']['device']}  jax {report['versions']['jax']}  networks "
          f"{args.hidden}x{args.hidden}  (updates/s per agent; TD3 steps its actor every 2nd update, ZOSPI every update)")
    print("(scoring = the zeroth-order actor loss alone, as a share of the ZOSPI update; population 1 only)")
    print(f"{'precision':>9} {'pop':>4} {'batch':>5} {'cands':>5} {'dtype':>8} {'ZOSPI upd/s':>12} "
          f"{'TD3 upd/s':>10} {'ZOSPI/TD3 time':>15} {'scoring share':>13}")
    for r in rows:
        print(f"{r['precision']:>9} {r['population']:>4} {r['batch']:>5} {r['candidates']:>5} {r['score_dtype']:>8} "
              f"{r['zospi_updates_per_s']:>12.1f} {r['td3_updates_per_s']:>10.1f} {r['zospi_over_td3_time']:>15.2f} "
              f"{r['scoring_fraction']:>13.2f}")
    for r in rows:
        if r["diagnostics_cost"] == r["diagnostics_cost"]:  # timed: with / without, with measured twice around
            print(f"diagnostics cost of the ZOSPI update (batch {r['batch']}, {r['candidates']} candidates): "
                  f"{100 * r['diagnostics_cost']:+.1f}%")
    for r in rows:
        if r["target_met"] is not None:
            verdict = "met" if r["target_met"] else "MISSED"
            print(f"target ZOSPI/TD3 <= {TARGET}x at batch 256, 101 candidates ({r['precision']}, {r['score_dtype']}): "
                  f"{r['zospi_over_td3_time']:.2f}x {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
