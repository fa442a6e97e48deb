"""Figure 1(c): sample-based maximisation of a multi-peaked 1-D objective, by sampling range.

The paper's simulation: from a fixed start on a low peak, every iteration draws actions
uniformly within +-range of the current point, scores them and moves to the best one
(the current point is a candidate, so the value never drops). Small ranges climb the local
peak and stay there; large ones find the global peak. Ranges 0.01, 0.1, 0.3, 0.5, 1.0, 2.0,
curves averaged over 100 seeds. The step is the library's own zeroth-order step
(``sampling.sample_candidates`` with uniform local samples, no global ones), vmapped over
seeds and ranges and scanned over iterations: one compiled call for the whole figure.

    python -m experiments.fig1c_sampling_range                       # the paper's setting
    python -m experiments.fig1c_sampling_range --seeds 4 --iterations 5 --out /tmp/fig1c

Writes ``fig1c_sampling_range.png`` and ``fig1c_sampling_range.csv`` (range, iteration,
mean and std of the objective over seeds, fraction of seeds on the global peak).
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from experiments.common import exit_on_script_error, require_positive
from zospi_jax.core.sampling import best_candidates, sample_candidates

PROG = "experiments.fig1c_sampling_range"

RANGES = (0.01, 0.1, 0.3, 0.5, 1.0, 2.0)
START = -0.7
"""The top of the lowest peak (see ``objective``)."""
PEAKS = ((-0.7, 0.4, 0.1), (-0.4, 0.55, 0.08), (0.0, 0.7, 0.07), (0.45, 0.85, 0.05), (0.8, 1.0, 0.04))
"""(centre, height, width) of the objective's Gaussian bumps on [-1, 1]: each peak higher and
narrower than the one on its left, the global one at 0.8. Peaks are 0.3-0.45 apart, so a range
of 0.3 hops to the second peak only, and 0.5 or more can climb from peak to peak."""
GLOBAL_PEAK = 0.8


def objective(a: jax.Array) -> jax.Array:
    """A multi-peaked function of one action in [-1, 1]: Gaussian bumps over a small ripple."""
    bumps = sum(h * jnp.exp(-0.5 * ((a - c) / w) ** 2) for c, h, w in PEAKS)
    return bumps + 0.02 * jnp.cos(12.0 * a)


def run(ranges=RANGES, seeds: int = 100, iterations: int = 50, samples: int = 10, seed: int = 0) -> np.ndarray:
    """Objective value at the current point after each iteration: array [ranges, seeds, iterations + 1]."""

    def one(key, sample_range):
        def step(a, k):
            candidates = sample_candidates(k, a, n_local=samples, n_global=0, local_std=sample_range,
                                           local_dist="uniform", action_low=-1.0, action_high=1.0)
            a = best_candidates(candidates[None], objective(candidates[:, 0])[None])[0]
            return a, objective(a[0])

        a0 = jnp.full((1,), START)
        _, values = jax.lax.scan(step, a0, jax.random.split(key, iterations))
        return jnp.concatenate([objective(a0), values])

    keys = jax.random.split(jax.random.PRNGKey(seed), seeds)
    sweep = jax.jit(jax.vmap(lambda r: jax.vmap(lambda k: one(k, r))(keys)))
    return np.asarray(sweep(jnp.asarray(ranges, jnp.float32)))


@dataclass(frozen=True)
class Args:
    """The figure's settings (every field a flag: --seeds, --iterations, --samples, --out)."""

    seeds: int = 100
    """Seeds per sampling range; the curves are their mean."""
    iterations: int = 50
    """Zeroth-order steps from the start point."""
    samples: int = 10
    """Uniform samples per iteration."""
    out: Path = Path("experiments/results/fig1c")
    """Folder of the figure and the CSV (created)."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, prog=PROG, description=__doc__)
    with exit_on_script_error(PROG):
        require_positive(args, "seeds", "iterations", "samples")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    values = run(RANGES, args.seeds, args.iterations, args.samples)
    global_value = float(objective(jnp.asarray(GLOBAL_PEAK)))
    on_global = values > global_value - 0.05

    with (out / "fig1c_sampling_range.csv").open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["range", "iteration", "mean_value", "std_value", "fraction_on_global_peak"])
        for r, v, g in zip(RANGES, values, on_global):
            for t in range(v.shape[1]):
                writer.writerow([r, t, f"{v[:, t].mean():.6f}", f"{v[:, t].std():.6f}", f"{g[:, t].mean():.4f}"])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_f, ax_c) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [1, 1.4]})
    grid = np.linspace(-1, 1, 801)
    ax_f.plot(grid, np.asarray(objective(jnp.asarray(grid))), color="k")
    ax_f.plot([START], [float(objective(jnp.asarray(START)))], "o", color="r", label="start")
    ax_f.set_xlabel("action")
    ax_f.set_ylabel("Q value")
    ax_f.set_title("objective", fontsize=10)
    ax_f.legend(fontsize=8)
    steps = np.arange(values.shape[2])
    for r, v in zip(RANGES, values):
        ax_c.plot(steps, v.mean(axis=0), label=f"range={r}")
        ax_c.fill_between(steps, v.mean(axis=0) - 0.5 * v.std(axis=0), v.mean(axis=0) + 0.5 * v.std(axis=0), alpha=0.15)
    ax_c.set_xlabel("iteration")
    ax_c.set_ylabel("Q value of the current point")
    ax_c.set_title(f"uniform samples, {args.samples} per iteration, mean over {args.seeds} seeds", fontsize=10)
    ax_c.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "fig1c_sampling_range.png", dpi=120)
    plt.close(fig)

    print("range   final value   on global peak")
    for r, v, g in zip(RANGES, values, on_global):
        print(f"{r:<7} {v[:, -1].mean():>11.3f}   {100 * g[:, -1].mean():>13.0f}%")
    print(f"figure: {out / 'fig1c_sampling_range.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
