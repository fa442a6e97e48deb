"""MountainCarContinuous-v0 (gymnax): does ZOSPI's global sampling or ZOSPI-UCB's optimism get
out of the exploration trap that TD3 falls into?

The car must swing back and forth to reach the flag (+100); every step costs 0.1 a^2, so a
policy that never finds the flag learns to stand still (return about 0). Each algorithm trains
its seeds as one vmapped population (``zospi_jax.run.population.train_population``); every
evaluation is the mean greedy return of ``eval_episodes`` episodes.

    python experiments/mountaincar.py --out docs/data/mountaincar            # 3 seeds x 3 algorithms
    python experiments/mountaincar.py --out /tmp/mc --seeds 2 --total-steps 2000 --eval-every 1000   # smoke

Writes into ``--out``: ``returns.csv`` (algo, seed, env_steps, eval_return, train_return),
``final.csv`` (one row per algo and seed: final and best greedy return, whether a greedy
evaluation reached the flag, the best mean training return of a chunk), ``table.md`` (mean +- std
over seeds and a 95% bootstrap interval of the mean) and ``provenance.json`` (command, date,
commit, library versions, device). ``--report-only`` rebuilds the table from ``returns.csv``.
"""

from __future__ import annotations

import csv
import datetime
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from zospi_jax import Config
from zospi_jax.run.population import member_metrics, train_population
from zospi_jax.run.runner import versions

ENV = "gymnax/MountainCarContinuous-v0"
ALGOS = ("zospi", "zospi_ucb", "td3")
REACHED = 50.0
"""A return above this reached the flag (+100 less the action costs); standing still scores about 0."""


@dataclass(frozen=True)
class Args:
    """The MountainCar experiment's settings."""

    out: Path = Path("docs/data/mountaincar")
    """Results folder (created)."""
    algos: tuple[str, ...] = ALGOS
    """Algorithms to train, each as one population of --seeds seeds."""
    seeds: int = 3
    """Seeds per algorithm (0 .. seeds - 1)."""
    total_steps: int = 20_000
    """Environment interactions per seed (about 20 episodes of 999 steps, 5 in each of 4 envs)."""
    eval_every: int = 5_000
    """Interactions between greedy evaluations."""
    report_only: bool = False
    """Rebuild table.md from --out's returns.csv without training."""


def config(args: Args, algo: str) -> Config:
    """The shared settings, sized for a small CPU: 4 envs, one update per two interactions, small
    networks, 25 local and 25 global candidates (the action is one-dimensional)."""
    return Config.from_dict(dict(env=ENV, algo=algo, total_steps=args.total_steps, eval_every=args.eval_every, num_envs=4,
                  start_steps=min(5_000, args.total_steps // 2), eval_episodes=8, batch_size=64,
                  updates_per_step=2, actor_hidden=(32, 32), critic_hidden=(32, 32), n_local=25, n_global=25),
                            drop_foreign=True)  # the candidate counts are the zeroth-order algorithms' only


def interval(scores: np.ndarray, reps: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean over seeds (one task, so stratified is plain).

    Written out rather than taken from rliable, whose import fails in this environment
    (its ``arch`` dependency does not load with the installed pandas).
    """
    rng = np.random.default_rng(seed)
    means = scores[rng.integers(0, len(scores), size=(reps, len(scores)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def main(args: Args) -> list[dict]:
    """Trains every algorithm's population and writes the files listed in the module docstring."""
    args.out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        return report(args)
    record = provenance(args)  # before training: the commit and date the run started from
    rows, finals = [], []
    for algo in args.algos:
        base = config(args, algo)
        start = time.perf_counter()
        metrics = member_metrics(train_population(base, seeds=range(args.seeds)))
        wall = time.perf_counter() - start
        for seed in range(args.seeds):
            m = metrics[seed]
            for step, ev, tr in zip(m["env_steps"], m["eval_return"], m["train_return"]):
                rows.append(dict(algo=algo, seed=seed, env_steps=int(step), eval_return=float(ev),
                                 train_return=float(tr)))
            finals.append(dict(algo=algo, seed=seed, final_return=float(m["eval_return"][-1]),
                               best_return=float(np.max(m["eval_return"])),
                               greedy_reached=bool(np.max(m["eval_return"]) > REACHED),
                               best_train_return=_best(m["train_return"]), wall_time_s=wall))
        print(algo, [round(f["final_return"], 1) for f in finals if f["algo"] == algo], f"{wall:.0f} s", flush=True)
        # Rewritten after every algorithm, so that a stopped run keeps the ones it finished.
        done = args.algos[: args.algos.index(algo) + 1]
        _write_csv(args.out / "returns.csv", rows)
        _write_csv(args.out / "final.csv", finals)
        (args.out / "table.md").write_text(table(finals, done))
        (args.out / "provenance.json").write_text(json.dumps(record, indent=2))
    return finals


def report(args: Args) -> list[dict]:
    """final.csv and table.md again from returns.csv (the per-evaluation rows)."""
    with (args.out / "returns.csv").open() as f:
        rows = list(csv.DictReader(f))
    walls = {r["algo"]: r["wall_time_s"] for r in csv.DictReader((args.out / "final.csv").open())}
    finals = []
    algos = tuple(dict.fromkeys(r["algo"] for r in rows))
    for algo in algos:
        for seed in sorted({int(r["seed"]) for r in rows if r["algo"] == algo}):
            mine = [r for r in rows if r["algo"] == algo and int(r["seed"]) == seed]
            evals = np.array([float(r["eval_return"]) for r in mine])
            finals.append(dict(algo=algo, seed=seed, final_return=float(evals[-1]), best_return=float(evals.max()),
                               greedy_reached=bool(evals.max() > REACHED),
                               best_train_return=_best([float(r["train_return"]) for r in mine]),
                               wall_time_s=float(walls[algo])))
    _write_csv(args.out / "final.csv", finals)
    (args.out / "table.md").write_text(table(finals, algos))
    return finals


def table(finals: list[dict], algos: tuple[str, ...]) -> str:
    lines = ["| algorithm | final greedy return per seed | mean +- std | 95% interval of the mean "
             "| seeds whose greedy policy ever reached the flag | best mean training return of a chunk, per seed |",
             "| --- | --- | --- | --- | --- | --- |"]
    for algo in algos:
        fs = [f for f in finals if f["algo"] == algo]
        scores = np.array([f["final_return"] for f in fs])
        lo, hi = interval(scores)
        best = ", ".join(f"{f['best_train_return']:.1f}" for f in fs)
        lines.append(f"| {algo} | {', '.join(f'{s:.1f}' for s in scores)} | "
                     f"{scores.mean():.1f} +- {scores.std():.1f} | "
                     f"[{lo:.1f}, {hi:.1f}] | {sum(f['greedy_reached'] for f in fs)}/{len(fs)} | "
                     f"{best} |")
    return "\n".join(lines) + "\n"


def provenance(args: Args) -> dict:
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    from importlib import metadata

    return {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "date": datetime.datetime.now(
        datetime.timezone.utc).isoformat(timespec="seconds"), "commit": commit,
        "versions": {**versions(), "gymnax": metadata.version("gymnax")},
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "config": {a: config(args, a).to_dict() for a in args.algos}}


def _best(values) -> float:
    """The largest finite value (nan when no training episode ended in any chunk)."""
    finite = [float(v) for v in values if np.isfinite(v)]
    return max(finite, default=float("nan"))


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    main(tyro.cli(Args))
