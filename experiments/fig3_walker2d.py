"""Figure 3's local-range ablation on Walker2d beside the paper's: the sweep
``experiments/sweeps/fig3_local_range_walker2d.yaml`` (Gaussian local samples of std 0.1, 0.3,
0.5, uniform 0.5, the default local+global ZOSPI, and TD3; 100k steps, 5 seeds), then this
script draws its final returns beside the paper's::

    python -m zospi_jax.run.sweep experiments/sweeps/fig3_local_range_walker2d.yaml --out results/fig3_walker2d
    python -m experiments.fig3_walker2d --sweep results/fig3_walker2d

Reads the sweep's ``results.csv`` and writes ``fig3.png`` (final return per variant: every seed
a dot, mean +- std, and the paper's number) and ``fig3.md`` (mean +- std, the IQM with its 95%
stratified-bootstrap interval, the paper's number) into the sweep folder.
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from experiments.common import ScriptError, exit_on_script_error
from zospi_jax.analysis import stats

# The paper's Figure 3: Walker2d at 100k interactions (gym MuJoCo -v2).
PAPER = {"N(0.1)": 533, "N(0.3)": 554, "N(0.5)": 606, "U(0.5)": 570, "ZOSPI local+global": 681, "TD3": 342}


def finals(results_csv: Path) -> tuple[dict[str, list[float]], int]:
    """Per variant label, every seed's last evaluation return (plan order), and the steps it was at."""
    last: dict[str, tuple[str, float, int]] = {}
    for row in csv.DictReader(results_csv.open()):
        last[row["member"]] = (row["label"], float(row["eval_return"]), int(float(row["env_steps"])))
    out: dict[str, list[float]] = {}
    for label, value, _ in last.values():
        out.setdefault(label, []).append(value)
    return out, max(steps for _, _, steps in last.values())


def table(scores: dict[str, list[float]], steps: int) -> str:
    lines = [f"| variant | seeds | final return at {steps} steps | IQM [95% CI] | paper at 100k |",
             "| --- | --- | --- | --- | --- |"]
    for label, values in scores.items():
        value, (low, high) = stats.iqm_interval([values])
        lines.append(f"| {label} | {len(values)} | {np.mean(values):.0f} +- {np.std(values):.0f} | "
                     f"{value:.0f} [{low:.0f}, {high:.0f}] | {PAPER.get(label, '')} |")
    return "\n".join(lines) + "\n"


def figure(scores: dict[str, list[float]], steps: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4))
    x = np.arange(len(scores))
    means = [np.mean(v) for v in scores.values()]
    ax.bar(x - 0.2, means, 0.4, yerr=[np.std(v) for v in scores.values()], capsize=3,
           label=f"this project ({steps} steps)")
    for i, values in enumerate(scores.values()):
        ax.scatter(np.full(len(values), i - 0.2), values, s=10, color="k", alpha=0.5, zorder=3)
    ax.bar(x + 0.2, [PAPER.get(label, np.nan) for label in scores], 0.4, label="paper (gym -v2, 100k)")
    ax.set_xticks(x, list(scores), rotation=15)
    ax.set_ylabel("final evaluation return")
    ax.set_title("Walker2d: local sampling range (Figure 3)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class Args:
    """Figure 3's report settings."""

    sweep: Path
    """The sweep's results folder (holds results.csv)."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, description=__doc__)
    with exit_on_script_error("fig3_walker2d"):
        results = args.sweep / "results.csv"
        if not results.is_file():
            raise ScriptError(f"--sweep: {str(results)!r} does not exist; run the sweep first")
        scores, steps = finals(results)
        text = table(scores, steps)
        (args.sweep / "fig3.md").write_text(text)
        figure(scores, steps, args.sweep / "fig3.png")
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
