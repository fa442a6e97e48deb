"""When does the global search pay? Dose and response on the two-peak probe.

``n_global`` in {0, 10, 50, 200} with ``n_local`` fixed at 50, and TD3 beside them, on
``probe_two_peak`` (a wide low peak at a = -0.5, a narrow high one at a = 0.8 that gradient ascent
from a ~ 0 never reaches) at a scale where the critic can fit the reward: one update per
interaction (20 envs, 20 updates per vectorised step, batch 32, 32x32 networks, 20k steps), 8 seeds
per cell as one vmapped population. Each evaluation records, beside the greedy return, the
zeroth-order diagnostics of the chunk (where a+ came from; ``zospi_jax.algos.zospi``).

    python -m experiments.zeroth_order --out docs/data/zeroth_order
    python -m experiments.zeroth_order --out /tmp/z --seeds 2 --smoke      # seconds

Writes into ``--out``: ``cells/<cell>.json`` (config, per-seed curves of the return and of every
diagnostic; finished cells are skipped on a rerun), ``table.md`` (per cell: seeds that found the high
peak with a Wilson 95% interval, the final return's mean with a bootstrap interval, the share of
winners that were global samples in the first and in the last chunk with updates), ``curves.png``
(success rate and global-winner share against steps) and ``versions.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from scipy.stats import binomtest

from experiments.baselines import mean_interval
from experiments.common import ScriptError, exit_on_script_error, markdown_table, run_missing_cells, write_versions
from zospi_jax import Config
from zospi_jax.population import train_population

PROBE = "probe_two_peak"
TOLERANCE = 0.05
"""Within this of a = 0.8 counts as found (half the high peak's width; experiments/probes.py)."""
CELLS = {"td3": dict(algo="td3"), **{f"zospi-global{n}": dict(algo="zospi", n_global=n) for n in (0, 10, 50, 200)}}
BASE = dict(env=PROBE, num_envs=20, updates_per_step=20, batch_size=32, start_steps=1000, actor_hidden=(32, 32),
            critic_hidden=(32, 32), eval_episodes=1, n_local=50, total_steps=20_000, eval_every=1000)


@dataclass
class Args:
    """n_global in {0, 10, 50, 200} (n_local 50) and TD3 on the two-peak probe, one update per interaction."""

    out: Path = Path("results/zeroth_order")
    """Output folder (created; finished cells are kept and skipped)."""
    cells: tuple[str, ...] = tuple(CELLS)
    """Which cells: td3, zospi-global0, zospi-global10, zospi-global50, zospi-global200."""
    seeds: int = 8
    """Seeds per cell."""
    smoke: bool = False
    """Tiny budgets (for tests)."""
    report_only: bool = False
    """Rebuild table.md and curves.png from cells/."""


def cell_config(cell: str, args: Args) -> Config:
    values = {**BASE, **CELLS[cell]}
    if args.smoke:
        values.update(total_steps=400, eval_every=200, start_steps=100, num_envs=4, updates_per_step=4, batch_size=8,
                      actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=min(values.get("n_global", 2), 2))
    return Config(**values)


def run_cell(cell: str, args: Args) -> dict:
    from envs import make_env

    config = cell_config(cell, args)
    start = time.perf_counter()
    (result,) = train_population(config, seeds=range(args.seeds))
    threshold = float(make_env(PROBE).raw.success_return(TOLERANCE))
    curves = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in result.metrics.items()
              if k not in ("env_steps", "wall_time")}
    return {"cell": cell, "config": config.to_dict(), "seeds": list(range(args.seeds)), "threshold": threshold,
            "env_steps": [int(s) for s in np.asarray(result.metrics["env_steps"])[0]], "curves": curves,
            "wall_s": time.perf_counter() - start}


def read_cells(out: Path) -> list[dict]:
    cells = {p.stem: json.loads(p.read_text()) for p in (out / "cells").glob("*.json")}
    return [cells[c] for c in CELLS if c in cells]


def _share(values: np.ndarray) -> float:
    """Mean over seeds of one chunk's global-winner share (nan chunks, before any update, skipped)."""
    return float(np.nanmean(values)) if np.any(np.isfinite(values)) else float("nan")


def report(out: Path) -> str:
    cells = read_cells(out)
    if not cells:
        raise ScriptError(f"{str(out)!r} holds no finished cells (cells/*.json) to report")
    rows = []
    for c in cells:
        returns = np.asarray(c["curves"]["eval_return"])
        found = returns[:, -1] >= c["threshold"]
        ci = binomtest(int(found.sum()), found.size).proportion_ci(method="wilson")
        low, high = mean_interval(returns[:, -1])
        wins = np.asarray(c["curves"].get("zo_from_global", np.full_like(returns, np.nan)))
        learned = [i for i in range(wins.shape[1]) if np.any(np.isfinite(wins[:, i]))]
        first = f"{_share(wins[:, learned[0]]):.2f}" if learned else "-"
        last = f"{_share(wins[:, learned[-1]]):.2f}" if learned else "-"
        rows.append([c["cell"], f"{int(found.sum())}/{found.size} [{ci.low:.2f}, {ci.high:.2f}]",
                     f"{returns[:, -1].mean():.2f} [{low:.2f}, {high:.2f}]", first, last, f"{c['wall_s']:.0f}"])
    table = markdown_table(["cell", "found a = 0.8 (final) [Wilson 95%]", "final return: mean [95% CI]",
                            "global-winner share, first chunk with updates", "same, last chunk", "wall s"], rows)
    (out / "table.md").write_text(table)
    _figure(out, cells)
    return table


def _figure(out: Path, cells: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_found, ax_global) = plt.subplots(1, 2, figsize=(10, 3.6))
    for c in cells:
        steps, color = c["env_steps"], f"C{list(CELLS).index(c['cell'])}"  # one colour per cell in both panels
        returns = np.asarray(c["curves"]["eval_return"])
        ax_found.plot(steps, np.mean(returns >= c["threshold"], axis=0), label=c["cell"], color=color)
        if "zo_from_global" in c["curves"]:
            wins = np.asarray(c["curves"]["zo_from_global"])
            ax_global.plot(steps, [_share(wins[:, i]) for i in range(wins.shape[1])], label=c["cell"], color=color)
    ax_found.set_ylabel("share of seeds at the high peak")
    ax_global.set_ylabel("share of a+ that were global samples")
    for ax in (ax_found, ax_global):
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    ax_found.legend(fontsize=8)
    ax_global.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(args: Args) -> str:
    out = Path(args.out)
    if not args.report_only:
        unknown = sorted(set(args.cells) - set(CELLS))
        if unknown:
            raise ScriptError(f"--cells: unknown {', '.join(unknown)}; cells: {', '.join(CELLS)}")
        for cell in args.cells:
            cell_config(cell, args)
        write_versions(out, args)
        run_missing_cells(out, [(cell, lambda cell=cell: run_cell(cell, args)) for cell in args.cells], args.seeds)
    table = report(out)
    print(table)
    return table


if __name__ == "__main__":
    with exit_on_script_error("zeroth_order"):
        main(tyro.cli(Args))
