"""Jitted update throughput: updates/s of the ZOSPI update and of the TD3 update, side by side.

One run measures every setting on the same device, so the ratios are meaningful:

    python -m experiments.bench_updates                        # CPU default: batch 256, 101 candidates
    python -m experiments.bench_updates --batch 25 256 1024 --candidates 11 101 1001 \
        --population 1 64 --precision default highest --out bench_updates.json

For each (precision, population, batch, candidates) it times ``repeats`` compiled calls of a
``lax.scan`` over ``updates`` gradient updates (ZOSPI: critic step + zeroth-order actor step
every update; TD3: critic step every update, actor and targets every 2nd), after a warm-up
call, on a replay buffer filled with random maze transitions. The table (printed last) gives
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
import jax.numpy as jnp
import tyro

from experiments.common import ScriptError, exit_on_script_error, report_head, require_positive, write_json
from zospi_jax import Config
from zospi_jax.algos import Transition
from zospi_jax.replay import make_replay
from zospi_jax.training import make_trainer, trainer_population_axes

PROG = "experiments.bench_updates"
TARGET = 1.5
"""ZOSPI's update may take at most this many times TD3's at batch 256 and 101 candidates."""
TARGET_SETTING = (1, 256, 101)
"""(population, batch, candidates) of the target."""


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


def bench_config(algo: str, batch: int, candidates: int, hidden: int, score_dtype: str = "float32",
                 diagnostics: bool = True) -> Config:
    n_global = (candidates - 1) // 2
    return Config(algo=algo, batch_size=batch, n_local=candidates - 1 - n_global, n_global=n_global,
                  actor_hidden=(hidden, hidden), critic_hidden=(hidden, hidden), buffer_size=4096,
                  total_steps=4096, num_envs=8, eval_every=4096, score_dtype=score_dtype, diagnostics=diagnostics)


def time_scoring(batch: int, candidates: int, updates: int, repeats: int, hidden: int, score_dtype: str) -> float:
    """Seconds per zeroth-order target computation alone (sample, score B x C rows, argmax)."""
    config = bench_config("zospi", batch, candidates, hidden, score_dtype)
    trainer = make_trainer(config)
    hp = config.hyperparams()
    state = trainer.init(jax.random.PRNGKey(0), hp)
    actor_loss = trainer.algorithm.make_actor_loss(trainer.nets, config)
    obs_size = trainer.env_info.observation_size

    def many(key):
        def body(carry, k):
            obs = jax.random.uniform(k, (batch, obs_size), minval=-1, maxval=1)
            loss, aux = actor_loss(state.actor_params, state.view(), obs, k, hp)
            best_q = aux["q"]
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
                 hidden: int, score_dtype: str = "float32", diagnostics: bool = True) -> float:
    """Seconds per update per agent (population members run vmapped in one call); the
    algorithm's diagnostics are computed and returned unless ``diagnostics`` is off."""
    config = bench_config(algo, batch, candidates, hidden, score_dtype, diagnostics)
    trainer = make_trainer(config)
    hp = config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(0), population)
    # Shared step counters keep TD3's delayed-actor cond a cond under vmap (population_axes).
    axes = trainer_population_axes(trainer, hp)
    states = jax.jit(jax.vmap(lambda k: filled_state(trainer, k, 4096), out_axes=axes))(keys)

    def many(state, key):
        state, outputs = jax.lax.scan(lambda s, k: trainer.update(s, k, hp), state, jax.random.split(key, updates))
        return state, jax.tree.map(lambda x: x[-1], outputs)  # losses and diagnostics, so neither is left out

    run = jax.jit(jax.vmap(many, in_axes=(axes, 0), out_axes=(axes, 0)))
    states, out = run(states, keys)
    jax.block_until_ready(out)
    start = time.perf_counter()
    for _ in range(repeats):
        states, out = run(states, keys)
    jax.block_until_ready(out)
    return (time.perf_counter() - start) / (repeats * updates * population)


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
    """Timed calls per setting, after a warm-up call (the mean is reported)."""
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
