"""The paper's confounds, separated: does ZOSPI's lead over TD3 survive giving TD3 the same
updates per interaction, and what does the authors' perturbation network add?

The authors' ZOSPI made 10 updates per interaction at batch 25 through a perturbation network
(docs/authors_variant.md); the paper's TD3 made one at batch 256 or 25. This script runs, on each
env, {ZOSPI, TD3} x {batch 256 with 1 update per interaction; batch 25 with 10}, and ZOSPI with
the perturbation network (``perturb_phi=0.05``, as wide as the actor) at 10,
each cell's seeds as one vmapped population.

    python -m experiments.confounds --out docs/data/confounds                   # 2 envs x 5 cells, 4 seeds, 12k steps
    python -m experiments.confounds --out /tmp/c --envs maze16 --seeds 2 --smoke   # seconds

Envs: ``maze16`` (the Four-Solution-Maze at size 16) and ``idp`` (brax's inverted_double_pendulum
on the generalized backend, passed as an env object). Writes into ``--out``: ``cells/<env>-<cell>.json``
(config, per-seed curves, wall time; finished cells are skipped on a rerun), ``returns.csv``,
``table.md`` (per env and setting: final return and mean over evaluations per algorithm with 95%
bootstrap intervals of the mean, and P(ZOSPI > TD3) with its interval), ``curves.png`` and
``versions.json``. ``--report-only`` rebuilds the table and figure from ``cells/``.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from experiments.baselines import mean_interval
from experiments.common import ScriptError, exit_on_script_error, markdown_table, run_missing_cells, write_versions
from zospi_jax import Config
from zospi_jax.run.population import train_population
from zospi_jax.analysis.stats import improvement_interval

ENVS = ("maze16", "idp")
SETTINGS = {"b256x1": dict(batch_size=256, updates_per_interaction=1),
            "b25x10": dict(batch_size=25, updates_per_interaction=10)}
"""Replay batch and gradient updates per env interaction."""
CELLS = (("zospi", "b256x1"), ("td3", "b256x1"), ("zospi", "b25x10"), ("td3", "b25x10"), ("zospi+xi", "b25x10"))
"""(method, setting); zospi+xi is ZOSPI with the authors' perturbation network (phi 0.05)."""
BASE = dict(num_envs=8, eval_every=2000, start_steps=2000, eval_episodes=8, n_local=25, n_global=25)
"""The scale that fits a CPU: 51 candidates (ZOSPI's update cost is about proportional to them),
and the Config defaults' 64x64 actor and critic."""
# The perturbation network's widths here are the actor's (64x64), as in the authors' code, where
# actor, critic and perturbation network are all 400x300. At 400x300 beside 64x64 networks its 50
# samples per state at 10 updates per interaction would cost about 10^14 flops a cell: hours here.


@dataclass
class Args:
    """{ZOSPI, TD3} x {batch 256 x 1 update, batch 25 x 10 updates per interaction}, and ZOSPI with
    the perturbation network at 10."""

    out: Path = Path("results/confounds")
    """Output folder (created; finished cells in it are kept and skipped)."""
    envs: tuple[str, ...] = ENVS
    """maze16, idp."""
    cells: tuple[str, ...] = tuple(f"{m}-{s}" for m, s in CELLS)
    """Which cells: zospi-b256x1, td3-b256x1, zospi-b25x10, td3-b25x10, zospi+xi-b25x10."""
    seeds: int = 4
    """Seeds per cell (0 .. seeds - 1)."""
    total_steps: int = 12_000
    """Env interactions per seed."""
    smoke: bool = False
    """Tiny budgets and networks (for tests)."""
    report_only: bool = False
    """Rebuild table.md and curves.png from cells/ without training."""


def make_env_object(name: str):
    """The env object of ``idp`` (None for the registered maze)."""
    if name == "idp":
        from brax import envs as brax_envs

        return brax_envs.get_environment("inverted_double_pendulum", backend="generalized")
    return None


def cell_config(env: str, method: str, setting: str, args: Args) -> Config:
    values = dict(BASE, total_steps=args.total_steps, algo="td3" if method == "td3" else "zospi",
                  batch_size=SETTINGS[setting]["batch_size"])
    values["updates_per_step"] = SETTINGS[setting]["updates_per_interaction"] * values["num_envs"]
    if method == "zospi+xi":
        values["algo_kwargs"] = {"perturb_phi": 0.05}
    if env == "maze16":
        values.update(env="four_solution_maze", env_kwargs={"size": 16})
    elif env == "idp":
        values.update(env="inverted_double_pendulum", episode_length=1000)
    else:
        raise ValueError(f"unknown env {env!r}; envs: {', '.join(ENVS)}")
    if args.smoke:
        values.update(total_steps=800, eval_every=400, start_steps=200, num_envs=4, eval_episodes=2,
                      actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2, episode_length=50)
        values["updates_per_step"] = SETTINGS[setting]["updates_per_interaction"] * 4
        if env == "maze16":
            values.update(env_kwargs={"size": 8}, episode_length=0)
    config = Config(**values)
    if method == "zospi+xi":  # the perturbation network as wide as the actor
        config = config.replace(algo_kwargs={"perturb_phi": 0.05,
                                             "perturb_hidden": "x".join(map(str, config.actor_hidden))})
    return config


def run_cell(env: str, method: str, setting: str, args: Args) -> dict:
    config = cell_config(env, method, setting, args)
    start = time.perf_counter()
    (result,) = train_population(config, seeds=range(args.seeds), env=make_env_object(env))
    curves = np.asarray(result.metrics["eval_return"], dtype=np.float64)
    return {"env": env, "method": method, "setting": setting, "config": config.to_dict(),
            "seeds": list(range(args.seeds)), "env_steps": [int(s) for s in np.asarray(result.metrics["env_steps"])[0]],
            "eval_return": curves.tolist(), "wall_s": time.perf_counter() - start}


def read_cells(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "cells").glob("*.json"))]


def _stat(values: np.ndarray) -> str:
    low, high = mean_interval(values)
    return f"{values.mean():.1f} [{low:.1f}, {high:.1f}]"


def report(out: Path) -> str:
    cells = read_cells(out)
    if not cells:
        raise ScriptError(f"{str(out)!r} holds no finished cells (cells/*.json) to report")
    with (out / "returns.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env", "method", "setting", "seed", "env_steps", "eval_return"])
        for c in cells:
            for seed, curve in zip(c["seeds"], c["eval_return"]):
                writer.writerows([c["env"], c["method"], c["setting"], seed, s, r] for s, r in zip(c["env_steps"], curve))
    by = {(c["env"], c["method"], c["setting"]): np.asarray(c["eval_return"]) for c in cells}
    rows = []
    for env, method, setting in sorted(by, key=lambda k: (ENVS.index(k[0]), CELLS.index(k[1:]))):
        curves = by[(env, method, setting)]
        td3 = by.get((env, "td3", setting))
        if method == "td3" or td3 is None:
            versus = ""
        else:
            p, (low, high) = improvement_interval([curves[:, -1]], [td3[:, -1]])
            p_auc, (low_auc, high_auc) = improvement_interval([curves.mean(axis=1)], [td3.mean(axis=1)])
            versus = f"{p:.2f} [{low:.2f}, {high:.2f}] / {p_auc:.2f} [{low_auc:.2f}, {high_auc:.2f}]"
        rows.append([env, setting, method, ", ".join(f"{v:.1f}" for v in curves[:, -1]), _stat(curves[:, -1]),
                     _stat(curves.mean(axis=1)), versus])
    table = markdown_table(["env", "batch x updates per interaction", "method", "final return per seed",
                            "final: mean [95% CI]", "mean over evaluations [95% CI]",
                            "P(method > TD3 at the same setting): final / mean over evaluations"], rows)
    (out / "table.md").write_text(table)
    _figure(out, cells)
    return table


def _figure(out: Path, cells: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = [e for e in ENVS if any(c["env"] == e for c in cells)]
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs):
        for c in (c for c in cells if c["env"] == env):
            curves = np.asarray(c["eval_return"])
            ax.plot(c["env_steps"], curves.mean(axis=0), label=f"{c['method']} {c['setting']}",
                    linestyle="-" if c["setting"] == "b256x1" else "--")
        ax.set_title(env)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("greedy return (mean over seeds)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(args: Args) -> str:
    out = Path(args.out)
    if not args.report_only:
        names = [f"{m}-{s}" for m, s in CELLS]
        unknown = sorted(set(args.cells) - set(names))
        if unknown:
            raise ScriptError(f"--cells: unknown {', '.join(unknown)}; cells: {', '.join(names)}")
        chosen = [cell for cell, name in zip(CELLS, names) if name in args.cells]
        for env in args.envs:
            for method, setting in chosen:
                cell_config(env, method, setting, args)  # every config checked before anything trains
        write_versions(out, args)
        run_missing_cells(out, [(f"{env}-{m}-{s}", lambda env=env, m=m, s=s: run_cell(env, m, s, args))
                                for env in args.envs for m, s in chosen], args.seeds)
    table = report(out)
    print(table)
    return table


if __name__ == "__main__":
    with exit_on_script_error("confounds"):
        main(tyro.cli(Args))
