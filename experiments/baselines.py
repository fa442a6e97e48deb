"""SAC beside ZOSPI and TD3 in the same trainer: the maze's default job, Pendulum and the
two-peak probe, several seeds each, with intervals.

Every (task, algorithm) cell trains its seeds as one vmapped population
(``zospi_jax.run.population.train_population``) and keeps each evaluation's mean greedy return.

    python -m experiments.baselines --out docs/data/baselines                   # 3 tasks x 3 algos
    python -m experiments.baselines --out /tmp/b --tasks pendulum --seeds 2 --smoke   # seconds

Writes into ``--out``: ``cells/<task>-<algo>.json`` (one per finished cell: the config, per-seed
curves, wall time; a rerun skips finished cells, so a stopped run loses at most the cell it was
in), ``returns.csv``, ``table.md`` (per task and algorithm: each seed's final return, their mean
and a 95% bootstrap interval of the mean, the mean over evaluations, and P(algo > td3) with its
interval), ``curves.png`` and ``versions.json`` (command, commit, versions, device).
``--report-only`` rebuilds the table and figure from ``cells/``.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from experiments.common import ScriptError, exit_on_script_error, markdown_table, run_missing_cells, write_versions
from zospi_jax import Config
from zospi_jax.run.population import train_population
from zospi_jax.analysis.stats import improvement_interval, interval

TASKS = ("maze", "pendulum", "two_peak")
PENDULUM = dict(env="gymnax/Pendulum-v1", total_steps=20_000, num_envs=4, eval_every=2000, start_steps=1000,
                eval_episodes=16, batch_size=128, updates_per_step=4, actor_hidden=(64, 64), critic_hidden=(64, 64))
"""tests/test_gymnax.py's Pendulum run (docs/environments.md)."""
ALGO_CHANGES = {"pendulum": {"zospi": dict(n_local=10, n_global=10)}}
"""Per task, what an algorithm changes of the task's settings (ZOSPI's 21 candidates on a 1-D action)."""


@dataclass
class Args:
    """SAC, ZOSPI and TD3 on the same envs, budgets and seeds."""

    out: Path = Path("results/baselines")
    """Output folder (created; finished cells in it are kept and skipped)."""
    tasks: tuple[str, ...] = TASKS
    """maze (Config() as it is: the default job), pendulum (gymnax/Pendulum-v1, 20k steps),
    two_peak (probe_two_peak at experiments/probes.py's scale, 20k steps)."""
    algos: tuple[str, ...] = ("zospi", "td3", "sac")
    """Algorithms (registered names)."""
    seeds: int = 4
    """Seeds per cell (0 .. seeds - 1)."""
    smoke: bool = False
    """Tiny budgets and networks (for tests)."""
    report_only: bool = False
    """Rebuild table.md and curves.png from cells/ without training."""


def task_config(task: str, algo: str, smoke: bool = False) -> Config:
    if task == "maze":
        values = {}
    elif task == "pendulum":
        values = dict(PENDULUM)
    elif task == "two_peak":
        from experiments.probes import SCALE

        values = dict(SCALE, env="probe_two_peak", total_steps=20_000, eval_every=500)
    else:
        raise ValueError(f"unknown task {task!r}; tasks: {', '.join(TASKS)}")
    values.update(algo=algo, **ALGO_CHANGES.get(task, {}).get(algo, {}))
    if smoke:
        values.update(total_steps=800, eval_every=400, start_steps=200, num_envs=4, eval_episodes=2, batch_size=16,
                      actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2, buffer_size=800)
        if task == "maze":
            values["env_kwargs"] = {"size": 8}
    return Config.from_dict(values, drop_foreign=True)  # one base for every algorithm


def run_cell(task: str, algo: str, args: Args) -> dict:
    config = task_config(task, algo, args.smoke)
    start = time.perf_counter()
    (result,) = train_population(config, seeds=range(args.seeds))
    curves = np.asarray(result.metrics["eval_return"], dtype=np.float64)  # [seeds, evaluations]
    return {"task": task, "algo": algo, "config": config.to_dict(), "seeds": list(range(args.seeds)),
            "env_steps": [int(s) for s in np.asarray(result.metrics["env_steps"])[0]],
            "eval_return": curves.tolist(), "wall_s": time.perf_counter() - start}


def read_cells(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "cells").glob("*.json"))]


def mean_interval(values: np.ndarray) -> tuple[float, float]:
    """The 95% bootstrap interval of the mean of ``values`` (``zospi_jax.analysis.stats.interval``)."""
    return interval(lambda draws: np.mean(draws[0], axis=1), [values])


def report(out: Path) -> str:
    cells = read_cells(out)
    if not cells:
        raise ScriptError(f"{str(out)!r} holds no finished cells (cells/*.json) to report")
    with (out / "returns.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "algo", "seed", "env_steps", "eval_return"])
        for c in cells:
            for seed, curve in zip(c["seeds"], c["eval_return"]):
                writer.writerows([c["task"], c["algo"], seed, s, r] for s, r in zip(c["env_steps"], curve))
    by = {(c["task"], c["algo"]): c for c in cells}
    rows = []
    for c in cells:
        final = np.asarray(c["eval_return"])[:, -1]
        auc = np.mean(np.asarray(c["eval_return"]), axis=1)
        low, high = mean_interval(final)
        td3 = by.get((c["task"], "td3"))
        if td3 is None or c["algo"] == "td3":
            versus = ""
        else:
            p, (p_low, p_high) = improvement_interval([final], [np.asarray(td3["eval_return"])[:, -1]])
            versus = f"{p:.2f} [{p_low:.2f}, {p_high:.2f}]"
        rows.append([c["task"], c["algo"], ", ".join(f"{v:.1f}" for v in final),
                     f"{final.mean():.1f} [{low:.1f}, {high:.1f}]", f"{auc.mean():.1f}", versus,
                     f"{c['wall_s']:.0f}"])
    table = markdown_table(["task", "algo", "final return per seed", "mean [95% CI]", "mean over evaluations",
                            "P(algo > td3) [95% CI]", "wall s"], rows)
    (out / "table.md").write_text(table)
    _figure(out, cells)
    return table


def _figure(out: Path, cells: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({c["task"] for c in cells}, key=TASKS.index)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for c in (c for c in cells if c["task"] == task):
            curves = np.asarray(c["eval_return"])
            ax.plot(c["env_steps"], curves.mean(axis=0), label=c["algo"])
            ax.fill_between(c["env_steps"], curves.min(axis=0), curves.max(axis=0), alpha=0.15)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("greedy return (mean; band: min-max over seeds)")
    axes[0][-1].legend()
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(args: Args) -> str:
    out = Path(args.out)
    if not args.report_only:
        for task in args.tasks:
            for algo in args.algos:
                task_config(task, algo, args.smoke)  # every cell's config checked before anything trains
        write_versions(out, args)
        run_missing_cells(out, [(f"{task}-{algo}", lambda task=task, algo=algo: run_cell(task, algo, args))
                                for task in args.tasks for algo in args.algos], args.seeds)
    table = report(out)
    print(table)
    return table


if __name__ == "__main__":
    with exit_on_script_error("baselines"):
        main(tyro.cli(Args))
