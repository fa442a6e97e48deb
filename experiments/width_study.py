"""How env width trades sample efficiency for speed: ZOSPI and TD3 on hopper at 8, 40, 128 and 512
envs per agent, one update per interaction, 5 seeds, each width a run of ``experiments/locomotion.py``.

    python -m experiments.width_study --out results/width                      # train every width, then the report
    python -m experiments.width_study --out results/width --widths 8 --resume  # go on with a width cut short
    python -m experiments.width_study --out results/width --report-only        # figure and table from the run files

Each width trains in ``<out>/envs-<W>/`` (locomotion.py's files: ``runs/<task>-<algo>.json`` and
its table); ``--checkpoint``/``--resume``/``--max-chunks`` pass through. The budget is 307,200
steps with an evaluation every 30,720: the nearest to 300k that every width divides into ten equal
intervals (300,000 is not a multiple of 128 or 512 envs). The report, from the run files alone:
``width.png`` (final return against width, every seed a dot, mean +- std; wall time of each run
against width: training chunks, and compile) and ``width.md`` (the same as a table, with the last-3
mean, the IQM interval and the device each run trained on). Wall times compare only between runs
on the same card: the table names it.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from experiments import locomotion
from experiments.common import ScriptError, exit_on_script_error
from zospi_jax.algos import algorithm_names
from zospi_jax.analysis import stats

WIDTHS = (8, 40, 128, 512)
STEPS, EVAL_EVERY = 307_200, 30_720


def train(args) -> None:
    """One locomotion.py call per width, into ``<out>/envs-<W>``."""
    for width in args.widths:
        argv = ["--out", str(args.out / f"envs-{width}"), "--tasks", args.task, "--algos", *args.algos,
                "--steps", str(args.steps), "--eval-every", str(args.eval_every), "--seeds", str(args.seeds),
                "--num-envs", str(width)]
        argv += [flag for flag, on in (("--checkpoint", args.checkpoint), ("--resume", args.resume),
                                       ("--smoke", args.smoke)) if on]
        argv += ["--max-chunks", str(args.max_chunks)] if args.max_chunks else []
        locomotion.main(argv)


def collect(out: Path) -> list[dict]:
    """Every run file under ``<out>/envs-*/runs/``, as rows sorted by algorithm and width."""
    rows = []
    for path in out.glob("envs-*/runs/*.json"):
        run = json.loads(path.read_text())
        if not run.get("returns"):
            continue
        width = (run.get("config") or run.get("settings"))["num_envs"]
        finals = [c[-1] for c in run["returns"]]
        rows.append(dict(task=run["task"], algo=run["algo"], width=width, steps=run["steps"][-1], finals=finals,
                         last3=stats.last_mean(run["returns"]).tolist(), run_s=run["run_s"],
                         compile_s=run["compile_s"], complete=run.get("complete", True),
                         device=run.get("versions", {}).get("device", "unknown")))
    return sorted(rows, key=lambda r: (r["task"], r["algo"], r["width"]))


def table(rows: list[dict]) -> str:
    lines = ["| task | method | envs per agent | steps | seeds | final return | last 3 evaluations | "
             "IQM of final [95% CI] | run s | compile s | device |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        value, (low, high) = stats.iqm_interval([r["finals"]])
        partial = "" if r["complete"] else " (partial)"
        lines.append(f"| {r['task']} | {locomotion.METHODS.get(r['algo'], r['algo'])} | {r['width']} | {r['steps']} | "
                     f"{len(r['finals'])} | {np.mean(r['finals']):.0f} +- {np.std(r['finals']):.0f}{partial} | "
                     f"{np.mean(r['last3']):.0f} +- {np.std(r['last3']):.0f} | {value:.0f} [{low:.0f}, {high:.0f}] | "
                     f"{r['run_s']:.0f} | {r['compile_s']:.0f} | {r['device']} |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    """Final return (every seed a dot, mean +- std) and wall time against width, per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ret, wall) = plt.subplots(1, 2, figsize=(10, 4))
    for algo in sorted({r["algo"] for r in rows}):
        mine = [r for r in rows if r["algo"] == algo]
        widths = np.array([r["width"] for r in mine])
        label = locomotion.METHODS.get(algo, algo)
        line = ret.errorbar(widths, [np.mean(r["finals"]) for r in mine], [np.std(r["finals"]) for r in mine],
                            marker="o", capsize=3, label=label)
        for r in mine:
            ret.scatter(np.full(len(r["finals"]), r["width"]), r["finals"], s=10, alpha=0.4, color=line[0].get_color())
        wall.plot(widths, [r["run_s"] for r in mine], marker="o", color=line[0].get_color(), label=f"{label}: training")
        wall.plot(widths, [r["compile_s"] for r in mine], marker="x", ls=":", color=line[0].get_color(),
                  label=f"{label}: compile")
    steps = max(r["steps"] for r in rows)
    for ax in (ret, wall):
        ax.set_xscale("log", base=2)
        ax.set_xticks(sorted({r["width"] for r in rows}), [str(w) for w in sorted({r["width"] for r in rows})])
        ax.set_xlabel("envs per agent (one update per interaction)")
        ax.legend(fontsize=8)
    ret.set_ylabel(f"final evaluation return ({steps} steps)")
    wall.set_ylabel("wall time per run (s, all seeds vmapped)")
    devices = sorted({r["device"] for r in rows})
    fig.suptitle(f"{', '.join(sorted({r['task'] for r in rows}))}: width study ({', '.join(devices)})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(out: Path) -> str:
    rows = collect(out)
    if not rows:
        raise SystemExit(f"width_study: no run files under {out}/envs-*/runs/")
    text = table(rows)
    (out / "width.md").write_text(text)
    try:
        figure(rows, out / "width.png")
    except ImportError:  # the GPU machine has no matplotlib: the figure is drawn from the run files later
        pass
    return text


@dataclass(frozen=True)
class Args:
    """The width study's settings."""

    out: Path
    """Results folder: envs-<W>/ per width, width.png and width.md."""
    task: Literal[locomotion.TASKS] = "hopper"
    """The brax task."""
    widths: tuple[int, ...] = WIDTHS
    """Envs per agent (each with as many updates per vectorised step)."""
    algos: tuple[Literal[algorithm_names()], ...] = ("zospi", "td3")
    """Methods to train."""
    steps: int = STEPS
    """Environment interactions per seed."""
    eval_every: int = EVAL_EVERY
    """Interactions between evaluations; every width must divide it."""
    seeds: int = 5
    """Seeds per (width, method)."""
    checkpoint: bool = False
    """Passed to the locomotion script: keep each run's state after every chunk."""
    resume: bool = False
    """Passed to the locomotion script: continue unfinished runs."""
    max_chunks: int = 0
    """Passed to the locomotion script: stop each run after this many chunks (0: no limit)."""
    smoke: bool = False
    """Tiny networks and 8-step episodes (tests)."""
    report_only: bool = False
    """Build the figure and table from the run files without training."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, description=__doc__)
    with exit_on_script_error("width_study"):
        if not args.report_only:
            for width in args.widths:  # every width checked before the first one trains
                if width <= 0 or args.eval_every % width or args.steps % args.eval_every:
                    raise ScriptError(f"--widths: {width} envs must divide the evaluation interval "
                                      f"({args.eval_every} steps), which must divide --steps ({args.steps})")
            train(args)
        print(report(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
