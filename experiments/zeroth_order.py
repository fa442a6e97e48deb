"""When does the global search pay? Dose and response on the two-peak probe and on the maze.

``n_global`` in {0, 10, 50, 200} with ``n_local`` fixed at 50, and TD3 beside them, on
``probe_two_peak`` (a wide low peak at a = -0.5, a narrow high one at a = 0.8 that gradient ascent
from a ~ 0 never reaches) at a scale where the critic can fit the reward: one update per
interaction (20 envs, 20 updates per vectorised step, batch 32, 32x32 networks, 20k steps), 8 seeds
per cell as one vmapped population. Each evaluation records, beside the greedy return, the
zeroth-order diagnostics of the chunk (where a+ came from; ``zospi_jax.algos.zospi``).

    python -m experiments.zeroth_order --out docs/data/zeroth_order
    python -m experiments.zeroth_order --out /tmp/z --seeds 2 --smoke      # seconds

``--study maze`` runs the same dose and response on the Four-Solution-Maze (N=32, the ``Config``
defaults: 8 envs, batch 128, 64x64 networks, 50 local samples, but 2 updates per vectorised step
in place of 4, so that the six cells of 8 seeds fit about two hours of a 2-core CPU) at 100k steps, with ZOSPI-UCB and TD3 beside it: the greedy return and the diagnostics every 5k steps,
and at 100k each seed's nearest-region fraction (the share of a 16x16 grid of starts whose greedy
rollout ends in the region nearest to the start).

    python -m experiments.zeroth_order --study maze --out docs/data/zeroth_order_maze

Writes into ``--out``: ``cells/<cell>.json`` (config, per-seed curves of the return and of every
diagnostic; finished cells are skipped on a rerun), ``table.md`` (per cell: seeds that found the high
peak with a Wilson 95% interval, the final return's mean with a bootstrap interval, the share of
winners that were global samples in the first and in the last chunk with updates), ``curves.png``
(success rate and global-winner share against steps) and ``versions.json``; for the maze, the table
gives the nearest-region fraction in place of "found" (and P(fraction > TD3's)), ``curves.png`` the
return, and ``diagnostics.png`` the diagnostics over time.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro
from scipy.stats import binomtest

from experiments.baselines import mean_interval
from zospi_jax.analysis.stats import improvement_interval
from experiments.common import ScriptError, exit_on_script_error, markdown_table, run_missing_cells, write_versions
from zospi_jax import Config
from zospi_jax.run.population import train_population

PROBE = "probe_two_peak"
TOLERANCE = 0.05
"""Within this of a = 0.8 counts as found (half the high peak's width; experiments/probes.py)."""
CELLS = {"td3": dict(algo="td3"), **{f"zospi-global{n}": dict(algo="zospi", n_global=n) for n in (0, 10, 50, 200)}}
BASE = dict(env=PROBE, num_envs=20, updates_per_step=20, batch_size=32, start_steps=1000, actor_hidden=(32, 32),
            critic_hidden=(32, 32), eval_episodes=1, n_local=50, total_steps=20_000, eval_every=1000)
MAZE_CELLS = {"td3": dict(algo="td3"), **{f"zospi-global{n}": dict(algo="zospi", n_global=n) for n in (0, 10, 50, 200)},
              "zospi-actor2": dict(algo="zospi", actor_every=2), "zospi_ucb": dict(algo="zospi_ucb")}
"""zospi-global50 is ZOSPI at the Config defaults (its actor on every update, its targets every 2);
zospi-actor2 is the same with its actor every 2 updates, TD3's schedule, so that it matches TD3's
critic updates, actor steps and target updates; zospi_ucb runs ZOSPI's search too (K=5, phi=1,
50 + 50) with its actor and targets on every update."""
MAZE_BASE = dict(env="four_solution_maze", n_local=50, total_steps=100_000, eval_every=5000, updates_per_step=2)
"""25k updates per seed (the default job's 24k at 48k steps): half the Config's updates per
interaction, which keeps each cell of 8 seeds within about 25 minutes on 2 cores."""
MAZE_GRID = 16
"""Start grid side of the nearest-region fraction (as the maze page)."""
PROBE_VARIANTS = {"zospi": ("maze", {}), "refine": ("refine", {}), "authors": ("authors", {}),
                  "td3": ("maze", {"algo": "td3"}), "sac": ("sac", {})}
"""variant -> (preset, changes): as experiments/probes.py, with SAC."""
PROBE_TOLERANCE = {"probe_two_peak": 0.05, "probe_narrow_far": 0.025}
"""Half the global peak's width, as experiments/probes.py."""
PROBE_CELLS = {f"{v}-{probe.removeprefix('probe_')}": dict(variant=v, env=probe)
               for probe in PROBE_TOLERANCE for v in PROBE_VARIANTS}
PROBE_SCALE = {k: v for k, v in BASE.items() if k not in ("env", "n_local")}
"""Each variant's preset at the dose study's scale (one update per interaction, batch 32, 32x32
networks, 1000 random steps, 20k steps), where the critic fits the reward; the authors'
perturbation network as wide as the actor (32x32)."""
STUDIES = {"two_peak": (CELLS, BASE), "maze": (MAZE_CELLS, MAZE_BASE), "probes": (PROBE_CELLS, PROBE_SCALE)}


@dataclass
class Args:
    """n_global in {0, 10, 50, 200} (n_local 50) and TD3 on the two-peak probe, one update per interaction."""

    out: Path = Path("results/zeroth_order")
    """Output folder (created; finished cells are kept and skipped)."""
    study: Literal["two_peak", "maze", "probes"] = "two_peak"
    """two_peak (n_global on the probe, 20k steps), maze (n_global on the maze, 100k steps, with
    zospi_ucb) or probes (zospi, refine, authors, td3 and sac from their presets on two_peak and
    narrow_far at one update per interaction)."""
    cells: tuple[str, ...] = ()
    """Which cells (default: all of the study's): td3, zospi-global0, zospi-global10, zospi-global50,
    zospi-global200, zospi-actor2 and zospi_ucb on the maze."""
    seeds: int = 8
    """Seeds per cell."""
    smoke: bool = False
    """Tiny budgets (for tests)."""
    report_only: bool = False
    """Rebuild table.md and curves.png from cells/."""


def study_cells(args: Args) -> dict[str, dict]:
    return STUDIES[args.study][0]


def cell_config(cell: str, args: Args) -> Config:
    cells, base = STUDIES[args.study]
    if args.study == "probes":
        preset, changes = PROBE_VARIANTS[cells[cell]["variant"]]
        values = {**Config.from_preset(preset).to_dict(), **changes, **base, "env": cells[cell]["env"]}
        if cells[cell]["variant"] == "authors":  # xi as wide as the actor
            values["perturb_hidden"] = "x".join(map(str, base["actor_hidden"]))
    else:
        values = {**base, **cells[cell]}
    if args.smoke:
        values.update(total_steps=400, eval_every=200, start_steps=100, num_envs=4, updates_per_step=4, batch_size=8,
                      actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=min(values.get("n_global", 2), 2))
        if args.study == "maze":
            values.update(env_kwargs={"size": 8}, ensemble_size=2)
    return Config.from_dict(values, drop_foreign=True)  # a base shared by the cells' algorithms


def run_cell(cell: str, args: Args) -> dict:
    from zospi_jax.envs import make_env
    from zospi_jax.trainer import make_trainer

    config = cell_config(cell, args)
    start = time.perf_counter()
    (result,) = train_population(config, seeds=range(args.seeds))
    curves = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in result.metrics.items()
              if k not in ("env_steps", "wall_time")}
    row = {"cell": cell, "study": args.study, "config": config.to_dict(), "seeds": list(range(args.seeds)),
           "env_steps": [int(s) for s in np.asarray(result.metrics["env_steps"])[0]], "curves": curves}
    if args.study == "maze":
        from experiments.maze_experiment import nearest_region_fractions

        maze = make_env(config.env, env_kwargs=config.env_settings).raw
        actor = make_trainer(config).nets.actor
        row["nearest_region_fraction"] = nearest_region_fractions(maze, actor.apply, result.state.actor_params,
                                                                  MAZE_GRID).tolist()
    else:
        tolerance = PROBE_TOLERANCE.get(config.env, TOLERANCE)
        row["threshold"] = float(make_env(config.env).raw.success_return(tolerance))
    row["wall_s"] = time.perf_counter() - start
    return row


def read_cells(out: Path) -> list[dict]:
    cells = {p.stem: json.loads(p.read_text()) for p in (out / "cells").glob("*.json")}
    order = list(CELLS) + [c for c in MAZE_CELLS if c not in CELLS] + list(PROBE_CELLS)
    return [cells[c] for c in order if c in cells]


def global_wins(curves: dict) -> np.ndarray | None:
    """Per seed and evaluation, the share of a+ that came from the global samples: the global samples
    themselves, or (``zo_search=refine``) the points refined from them; None without a zeroth-order step."""
    if "zo_from_global" not in curves:
        return None
    return np.asarray(curves["zo_from_global"]) + np.asarray(curves.get("zo_from_refined", 0.0))


def _share(values: np.ndarray) -> float:
    """Mean over seeds of one chunk's global-winner share (nan chunks, before any update, skipped)."""
    return float(np.nanmean(values)) if np.any(np.isfinite(values)) else float("nan")


def report(out: Path) -> str:
    cells = read_cells(out)
    if not cells:
        raise ScriptError(f"{str(out)!r} holds no finished cells (cells/*.json) to report")
    maze = cells[0].get("study") == "maze"
    baseline = next((np.asarray(c["nearest_region_fraction"]) for c in cells if maze and c["cell"] == "td3"), None)
    rows = []
    for c in cells:
        returns = np.asarray(c["curves"]["eval_return"])
        if maze:
            fractions = np.asarray(c["nearest_region_fraction"])
            f_low, f_high = mean_interval(fractions)
            outcome = f"{fractions.mean():.2f} [{f_low:.2f}, {f_high:.2f}]"
            if baseline is not None:
                p, (p_low, p_high) = improvement_interval([fractions], [baseline])
                over_td3 = [f"{p:.2f} [{p_low:.2f}, {p_high:.2f}]" if c["cell"] != "td3" else "-"]
        else:
            found = returns[:, -1] >= c["threshold"]
            ci = binomtest(int(found.sum()), found.size).proportion_ci(method="wilson")
            outcome = f"{int(found.sum())}/{found.size} [{ci.low:.2f}, {ci.high:.2f}]"
        low, high = mean_interval(returns[:, -1])
        wins = global_wins(c["curves"])
        wins = np.full_like(returns, np.nan) if wins is None else wins
        learned = [i for i in range(wins.shape[1]) if np.any(np.isfinite(wins[:, i]))]
        first = f"{_share(wins[:, learned[0]]):.2f}" if learned else "-"
        last = f"{_share(wins[:, learned[-1]]):.2f}" if learned else "-"
        digits = 1 if maze else 2
        speed = []
        if maze:  # how fast: the return averaged over every evaluation of the run
            over_run = returns.mean(axis=1)
            s_low, s_high = mean_interval(over_run)
            speed = [f"{over_run.mean():.1f} [{s_low:.1f}, {s_high:.1f}]"]
        rows.append([c["cell"], outcome, *(over_td3 if baseline is not None else []),
                     f"{returns[:, -1].mean():.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]", *speed,
                     first, last, f"{c['wall_s']:.0f}"])
    outcome_head = ("nearest-region fraction at the end: mean [95% CI]" if maze
                    else "found the optimum (final) [Wilson 95%]" if cells[0].get("study") == "probes"
                    else "found a = 0.8 (final) [Wilson 95%]")
    table = markdown_table(["cell", outcome_head, *(["P(fraction > TD3's) [95% CI]"] if baseline is not None else []),
                            "final return: mean [95% CI]",
                            *(["return averaged over the evaluations [95% CI]"] if maze else []),
                            "global-winner share, first chunk with updates", "same, last chunk", "wall s"], rows)
    (out / "table.md").write_text(table)
    _figure(out, cells)
    return table


def _figure(out: Path, cells: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maze = cells[0].get("study") == "maze"
    order = list(PROBE_CELLS) if cells[0].get("study") == "probes" else list(MAZE_CELLS)
    fig, (ax_found, ax_global) = plt.subplots(1, 2, figsize=(10, 3.6))
    for c in cells:
        steps, color = c["env_steps"], f"C{order.index(c['cell'])}"  # one colour per cell in both panels
        returns = np.asarray(c["curves"]["eval_return"])
        ax_found.plot(steps, returns.mean(axis=0) if maze else np.mean(returns >= c["threshold"], axis=0),
                      label=c["cell"], color=color)
        wins = global_wins(c["curves"])
        if wins is not None:
            ax_global.plot(steps, [_share(wins[:, i]) for i in range(wins.shape[1])], label=c["cell"], color=color)
    ax_found.set_ylabel("greedy return, mean over seeds" if maze else "share of seeds at the optimum")
    ax_global.set_ylabel("share of a+ that were global samples")
    for ax in (ax_found, ax_global):
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    ax_found.legend(fontsize=8)
    ax_global.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)
    if maze:
        _diagnostics_figure(out, cells, order, plt)


MAZE_PANELS = (("zo_improved", "share of states where a+ beats the centre"),
               ("zo_gain", "score gain of a+ over the centre"),
               ("zo_distance", "|a+ - pi(s)|"),
               ("ucb_bonus_share", "zospi_ucb: share of a+'s score from phi std"),
               ("q_gap", "td3: |Q1 - Q2| at pi(s)"))
"""The maze study's diagnostics over time (``diagnostics.png``), means over seeds."""


def _diagnostics_figure(out: Path, cells: list[dict], order: list[str], plt) -> None:
    fig, axes = plt.subplots(1, len(MAZE_PANELS), figsize=(4 * len(MAZE_PANELS), 3.4))
    for ax, (name, title) in zip(axes, MAZE_PANELS):
        for c in cells:
            if name in c["curves"]:
                values = np.asarray(c["curves"][name], dtype=np.float64)
                ax.plot(c["env_steps"], [_share(values[:, i]) for i in range(values.shape[1])], label=c["cell"],
                        color=f"C{order.index(c['cell'])}")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "diagnostics.png", dpi=100)
    plt.close(fig)


def main(args: Args) -> str:
    out = Path(args.out)
    if not args.report_only:
        cells = args.cells or tuple(study_cells(args))
        unknown = sorted(set(cells) - set(study_cells(args)))
        if unknown:
            raise ScriptError(f"--cells: unknown {', '.join(unknown)}; cells of --study {args.study}: "
                              f"{', '.join(study_cells(args))}")
        for cell in cells:
            cell_config(cell, args)
        write_versions(out, args)
        run_missing_cells(out, [(cell, lambda cell=cell: run_cell(cell, args)) for cell in cells], args.seeds)
    table = report(out)
    print(table)
    return table


if __name__ == "__main__":
    with exit_on_script_error("zeroth_order"):
        main(tyro.cli(Args))
