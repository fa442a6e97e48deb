"""The paper's confounds, separated: does ZOSPI's lead over TD3 survive giving TD3 the same
updates per interaction, and the same actor steps, and what does the authors' perturbation
network add?

The authors' ZOSPI made 10 updates per interaction at batch 25 through a perturbation network
(docs/authors_variant.md); the paper's TD3 made one at batch 256 or 25. This script runs, on each
env, {ZOSPI, TD3} x {batch 256 with 1 update per interaction; batch 25 with 10}, and ZOSPI with
the perturbation network (``perturb_phi=0.05``, as wide as the actor) at 10,
each cell's seeds as one vmapped population. ZOSPI steps its actor on every critic update and
TD3 on every second one (both update their targets every second one), so two more methods match
the actor steps as well: ``td3-actor1`` (TD3 with its actor on every update: ZOSPI's schedule)
and ``zospi-actor2`` (ZOSPI with its actor every 2 updates: TD3's), at 10 updates on both envs
and at 1 on the maze.

    python -m experiments.confounds --out docs/data/confounds --seeds 8         # every cell, 8 seeds, 12k steps
    python -m experiments.confounds --out /tmp/c --envs maze16 --seeds 2 --smoke   # seconds

Envs: ``maze16`` (the Four-Solution-Maze at size 16) and ``idp`` (brax's inverted_double_pendulum
on the generalized backend, passed as an env object). Writes into ``--out``: ``cells/<env>-<cell>.json``
(config, per-seed curves, wall time; finished cells are skipped on a rerun), ``returns.csv``,
``table.md`` (per env and setting: final return and mean over evaluations per algorithm with 95%
bootstrap intervals of the mean, and P(ZOSPI > TD3) with its interval; then each ZOSPI cell beside
the TD3 cell that matches its critic updates, actor steps and target updates, with the counts),
``settings.md`` (every cell's resolved settings), ``curves.png`` and ``versions.json``.
``--report-only`` rebuilds the tables and figure from ``cells/``. A finished cell with fewer seeds
than ``--seeds`` gains the missing ones (trained as their own population, then joined).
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
from experiments.common import (ScriptError, exit_on_script_error, markdown_table, run_missing_cells, write_json,
                                write_versions)
from zospi_jax import Config
from zospi_jax.envs import describe_env
from zospi_jax.run.population import train_population
from zospi_jax.analysis.stats import improvement_interval

ENVS = ("maze16", "idp")
SETTINGS = {"b256x1": dict(batch_size=256, updates_per_interaction=1),
            "b25x10": dict(batch_size=25, updates_per_interaction=10)}
"""Replay batch and gradient updates per env interaction."""
CELLS = (("zospi", "b256x1"), ("td3", "b256x1"), ("zospi", "b25x10"), ("td3", "b25x10"), ("zospi+xi", "b25x10"),
         ("td3-actor1", "b25x10"), ("zospi-actor2", "b25x10"), ("td3-actor1", "b256x1"), ("zospi-actor2", "b256x1"))
"""(method, setting); zospi+xi is ZOSPI with the authors' perturbation network (phi 0.05);
td3-actor1 is TD3 with its actor on every update, zospi-actor2 ZOSPI with its actor every 2."""
METHODS = {"zospi": ("zospi", {}), "td3": ("td3", {}), "zospi+xi": ("zospi", {"perturb_phi": 0.05}),
           "td3-actor1": ("td3", {"actor_every": 1}), "zospi-actor2": ("zospi", {"actor_every": 2})}
"""Each method's algorithm and its settings beyond the study's base (the widths of zospi+xi's
perturbation network are set from the actor's in ``cell_config``)."""
ONLY_ON = {("td3-actor1", "b256x1"): ("maze16",), ("zospi-actor2", "b256x1"): ("maze16",)}
"""Cells run on some envs only (the rest run on every env)."""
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
    """Which cells (``method-setting``; the b256x1 cells of td3-actor1 and zospi-actor2 run on the
    maze only)."""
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
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; methods: {', '.join(METHODS)}")
    algo, settings = METHODS[method]
    values = dict(BASE, total_steps=args.total_steps, algo=algo, batch_size=SETTINGS[setting]["batch_size"], **settings)
    values["updates_per_step"] = SETTINGS[setting]["updates_per_interaction"] * values["num_envs"]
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
    config = Config.from_dict(values, drop_foreign=True)  # BASE and the smoke sizes serve every algorithm
    if method == "zospi+xi":  # the perturbation network as wide as the actor
        config = config.with_settings(perturb_hidden="x".join(map(str, config.actor_hidden)))
    return config


def update_counts(config: Config) -> dict[str, int]:
    """Per seed: critic updates, actor steps and target updates of a whole run (learning starts
    on the first vectorised step after ``start_steps``; update i = 0, 1, ... steps the actor when
    i % actor_every == 0, the targets when i % target_every == 0)."""
    steps = config.total_steps // config.num_envs - config.start_steps // config.num_envs
    updates = steps * config.updates_per_step
    settings = config.algo_settings
    return {"critic updates": updates, "actor steps": -(-updates // settings.actor_every),
            "target updates": -(-updates // settings.target_every)}


def resolved_settings(config: Config) -> dict[str, object]:
    """What a cell trains with, as the page's settings table lists it."""
    s = config.algo_settings
    out = {"algo": config.algo, "batch": config.batch_size,
           "updates per interaction": config.updates_per_step // config.num_envs,
           "actor every": s.actor_every, "targets every": s.target_every,
           "candidates (local + global)": f"{s.n_local} + {s.n_global}" if config.algo == "zospi" else "-",
           "perturbation network": f"phi {s.perturb_phi}, {s.perturb_hidden}" if config.algo == "zospi" and s.perturb_phi > 0 else "-",
           "actor, critic widths": f"{'x'.join(map(str, config.actor_hidden))}, {'x'.join(map(str, config.critic_hidden))}",
           "env steps": config.total_steps, "envs": config.num_envs}
    return {**out, **update_counts(config)}


def chosen_cells(env: str, names: tuple[str, ...]) -> list[tuple[str, str]]:
    """The cells of ``names`` that run on ``env``."""
    return [(m, s) for m, s in CELLS if f"{m}-{s}" in names and env in ONLY_ON.get((m, s), ENVS)]


def run_cell(env: str, method: str, setting: str, args: Args, seeds: range | None = None) -> dict:
    config = cell_config(env, method, setting, args)
    seeds = range(args.seeds) if seeds is None else seeds
    start = time.perf_counter()
    env_object = make_env_object(env)
    (result,) = train_population(config, seeds=seeds, env=env_object)
    curves = np.asarray(result.metrics["eval_return"], dtype=np.float64)
    return {"env": env, "method": method, "setting": setting, "config": config.to_dict(),
            "env_object": describe_env(env_object) if env_object is not None else None,
            "seeds": list(seeds), "env_steps": [int(s) for s in np.asarray(result.metrics["env_steps"])[0]],
            "eval_return": curves.tolist(), "wall_s": time.perf_counter() - start}


def add_missing_seeds(out: Path, env: str, method: str, setting: str, args: Args) -> None:
    """A finished cell with fewer seeds than ``args.seeds`` gains the missing ones (their own
    population), after checking that it trained the settings the cell names today."""
    path = Path(out) / "cells" / f"{env}-{method}-{setting}.json"
    if not path.exists():
        return
    cell = json.loads(path.read_text())
    if len(cell["seeds"]) >= args.seeds:
        return
    config = cell_config(env, method, setting, args)
    if Config.from_dict(cell["config"]) != config:
        raise ScriptError(f"{path} trained other settings than the cell names now: remove it to train it again")
    more = run_cell(env, method, setting, args, seeds=range(len(cell["seeds"]), args.seeds))
    if more["env_steps"] != cell["env_steps"]:
        raise ScriptError(f"{path}: the new seeds were evaluated at other env steps")
    wall = cell["wall_s"] if isinstance(cell["wall_s"], list) else [cell["wall_s"]]
    print(f"{path.stem}: seeds {more['seeds'][0]}-{more['seeds'][-1]} added", flush=True)
    write_json(path, {**cell, "seeds": cell["seeds"] + more["seeds"], "eval_return": cell["eval_return"] + more["eval_return"],
                      "wall_s": wall + [more["wall_s"]], "env_object": more["env_object"]})


def read_cells(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "cells").glob("*.json"))]


def _stat(values: np.ndarray) -> str:
    low, high = mean_interval(values)
    return f"{values.mean():.1f} [{low:.1f}, {high:.1f}]"


MATCHED = (("zospi", "td3-actor1"), ("zospi-actor2", "td3"), ("zospi+xi", "td3-actor1"))
"""Each ZOSPI method beside the TD3 method with its schedule: the same critic updates, actor steps
and target updates at the same setting."""


def _versus(curves: np.ndarray, other: np.ndarray) -> str:
    p, (low, high) = improvement_interval([curves[:, -1]], [other[:, -1]])
    p_auc, (low_auc, high_auc) = improvement_interval([curves.mean(axis=1)], [other.mean(axis=1)])
    return f"{p:.2f} [{low:.2f}, {high:.2f}] / {p_auc:.2f} [{low_auc:.2f}, {high_auc:.2f}]"


def _order(key: tuple[str, str, str]) -> tuple[int, int]:
    return ENVS.index(key[0]), CELLS.index(key[1:])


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
    configs = {(c["env"], c["method"], c["setting"]): Config.from_dict(c["config"]) for c in cells}
    rows = []
    for env, method, setting in sorted(by, key=_order):
        curves = by[(env, method, setting)]
        td3 = by.get((env, "td3", setting))
        versus = "" if method.startswith("td3") or td3 is None else _versus(curves, td3)
        rows.append([env, setting, method, len(curves), ", ".join(f"{v:.1f}" for v in curves[:, -1]), _stat(curves[:, -1]),
                     _stat(curves.mean(axis=1)), versus])
    table = markdown_table(["env", "batch x updates per interaction", "method", "seeds", "final return per seed",
                            "final: mean [95% CI]", "mean over evaluations [95% CI]",
                            "P(method > TD3 at the same setting): final / mean over evaluations"], rows)
    matched = []
    for (env, method, setting) in sorted(by, key=_order):
        for zospi, td3 in MATCHED:
            key = (env, td3, setting)
            if method != zospi or key not in by:
                continue
            counts, other = update_counts(configs[(env, method, setting)]), update_counts(configs[key])
            if counts != other:
                raise ScriptError(f"{env} {setting}: {method} and {td3} do not match: {counts} against {other}")
            matched.append([env, setting, method, td3, *counts.values(), f"{len(by[(env, method, setting)])}, {len(by[key])}",
                            _versus(by[(env, method, setting)], by[key])])
    table += "\nEach ZOSPI cell beside the TD3 cell of the same critic updates, actor steps and target updates (per seed):\n\n"
    table += markdown_table(["env", "batch x updates per interaction", "zospi cell", "td3 cell", "critic updates",
                             "actor steps", "target updates", "seeds", "P(zospi > td3): final / mean over evaluations"],
                            matched)
    (out / "table.md").write_text(table)
    settings_rows = [[env, f"{method}-{setting}", *resolved_settings(configs[(env, method, setting)]).values()]
                     for env, method, setting in sorted(by, key=_order)]
    header = ["env", "cell", *resolved_settings(next(iter(configs.values()))).keys()]
    (out / "settings.md").write_text(markdown_table(header, settings_rows))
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
        chosen = [(env, m, s) for env in args.envs for m, s in chosen_cells(env, tuple(args.cells))]
        for env, method, setting in chosen:
            cell_config(env, method, setting, args)  # every config checked before anything trains
        write_versions(out, args)
        for env, method, setting in chosen:
            add_missing_seeds(out, env, method, setting, args)
        run_missing_cells(out, [(f"{env}-{m}-{s}", lambda env=env, m=m, s=s: run_cell(env, m, s, args))
                                for env, m, s in chosen], args.seeds)
    table = report(out)
    print(table)
    return table


if __name__ == "__main__":
    with exit_on_script_error("confounds"):
        main(tyro.cli(Args))
