"""Robustness on known answers: how often each ZOSPI variant and TD3 find a bandit's global optimum.

Each variant trains with its own preset (no per-probe tuning) on the one-step bandits of
``zospi_jax/envs/probes.py``, 16 seeds per cell as one vmapped population (``train_population``), and the
script reports, per cell, the fraction of seeds whose greedy action is within ``TOLERANCE`` of the
global optimum at 2k, 5k, 10k and 20k steps with a Wilson 95% interval, and the median number of
steps after which the policy stays there::

    python -m experiments.probes --out docs/data/probes
    python -m experiments.probes --out /tmp/probes --variants zospi td3 --probes probe_two_peak --seeds 4

Writes ``table.md``, ``curves.csv`` (variant, probe, seed, env_steps, eval_return, success),
``success.png`` and ``provenance.json`` into ``--out``, after every cell.

Variants: ``zospi`` (the ``maze`` preset: today's defaults), ``authors`` (the ``authors``
preset), ``refine`` (the ``refine`` preset: Algorithm 3) and ``td3`` (the ``maze`` preset with
algo td3). All of them run at one shared small scale (``SCALE``: 32x32 networks, batch 32, one
update per 20 interactions, 1000 random steps), so that the whole default run fits in about 25
CPU minutes; this replaces the presets' own networks, batch, update ratio, start steps and env
count (the authors' 25k random steps would outlast the run), and keeps every other value.

"Within tolerance" is read from the greedy evaluation return: the peaks are isotropic, so the
return is at least ``OneStepBandit.success_return(tol)`` exactly when the action is within tol of
the optimum (up to the other peaks' tails, which stretch the 6-D set to at most 1.09 tol on one
side; tests/test_probes.py). The final actions are checked against the distance
directly (``final_check`` in provenance.json).
"""

from __future__ import annotations

import csv
import datetime
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import tyro
from scipy.stats import binomtest

from zospi_jax.envs import make_env
from zospi_jax import Config
from zospi_jax.run.population import train_population
from zospi_jax.run.runner import versions
from zospi_jax.trainer import make_trainer

VARIANTS = {"zospi": ("maze", {}), "authors": ("authors", {}), "refine": ("refine", {}), "td3": ("maze", {"algo": "td3"})}
"""variant -> (preset, changes on top of it)."""
PROBES = ("probe_two_peak", "probe_narrow_far", "probe_multi_peak_6d")
TOLERANCE = {"probe_two_peak": 0.05, "probe_narrow_far": 0.025, "probe_multi_peak_6d": 0.15}
"""Distance to the optimum that counts as found: half the global peak's width (1-D) and 0.3 of
it in 6-D (reward >= 0.91 of the peak's 1.0)."""
SCALE = dict(num_envs=20, updates_per_step=1, batch_size=32, start_steps=1000, actor_hidden=(32, 32),
             critic_hidden=(32, 32), eval_episodes=1, buffer_size=0)
REPORT_STEPS = (2000, 5000, 10_000, 20_000)


@dataclass
class Args:
    """Probe robustness: success rates of ZOSPI variants and TD3 on bandits with known optima."""

    out: Path = Path("results/probes")
    """Output folder (created; files in it are replaced)."""
    variants: tuple[str, ...] = tuple(VARIANTS)
    """Variants to run: zospi, authors, refine, td3."""
    probes: tuple[str, ...] = PROBES
    """Probe envs to run."""
    seeds: int = 16
    """Seeds per cell, trained as one vmapped population."""
    total_steps: int = 20_000
    """Interactions per run."""
    eval_every: int = 500
    """Interactions between greedy evaluations (the resolution of the success curve)."""


def config_for(variant: str, probe: str, args: Args) -> Config:
    preset, changes = VARIANTS[variant]
    return Config.from_preset(preset, **{**changes, **SCALE, "env": probe, "total_steps": args.total_steps,
                                         "eval_every": args.eval_every})


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95% interval of a binomial proportion (scipy)."""
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def stay_step(steps: np.ndarray, success: np.ndarray) -> float:
    """The first evaluation step from which every later evaluation succeeds (inf: never)."""
    if not success[-1]:
        return float("inf")
    failed = np.flatnonzero(~success)
    return float(steps[0] if failed.size == 0 else steps[failed[-1] + 1])


def run_cell(variant: str, probe: str, args: Args) -> dict:
    config = config_for(variant, probe, args)
    info = make_env(probe)
    tol = TOLERANCE[probe]
    threshold = info.raw.success_return(tol)
    start = time.perf_counter()
    (result,) = train_population(config, seeds=range(args.seeds))
    wall = time.perf_counter() - start
    returns = np.asarray(result.metrics["eval_return"])  # [seeds, chunks]
    steps = np.asarray(result.metrics["env_steps"])[0]
    success = returns >= threshold
    actor = make_trainer(config).nets.actor
    obs = info.env.reset(jax.random.PRNGKey(0)).obs
    final_actions = np.asarray(jax.vmap(lambda p: actor.apply(p, obs))(result.state.actor_params))
    final_within = np.linalg.norm(final_actions - np.asarray(info.raw.optimum), axis=1) <= tol
    return dict(variant=variant, probe=probe, config=config, steps=steps, returns=returns, success=success,
                threshold=threshold, tol=tol, wall_s=wall, final_actions=final_actions,
                final_mismatches=int(np.sum(final_within != success[:, -1])))


def _rate(cell: dict, step: int) -> str:
    idx = np.flatnonzero(cell["steps"] == step)
    if idx.size == 0:
        return "n/a"
    k, n = int(cell["success"][:, idx[0]].sum()), cell["success"].shape[0]
    low, high = wilson(k, n)
    return f"{k}/{n} [{low:.2f}, {high:.2f}]"


def _median_stay(cell: dict) -> str:
    med = np.median([stay_step(cell["steps"], s) for s in cell["success"]])
    return f"> {int(cell['steps'][-1])}" if not np.isfinite(med) else f"{int(med)}"


def git_commit() -> str | None:
    """``git rev-parse HEAD`` with " (dirty)" when tracked files differ from it; None outside git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + (" (dirty)" if dirty else "")


def write_outputs(cells: list[dict], args: Args, argv: list[str], started: str, commit: str | None) -> None:
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    report = [s for s in REPORT_STEPS if s <= args.total_steps]
    lines = ["| probe | variant | " + " | ".join(f"found at {s // 1000}k" for s in report)
             + " | median steps until it stays |",
             "| --- | --- | " + " | ".join("---" for _ in report) + " | --- |"]
    for c in cells:
        lines.append(f"| {c['probe']} | {c['variant']} | " + " | ".join(_rate(c, s) for s in report)
                     + f" | {_median_stay(c)} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    with (out / "curves.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "probe", "seed", "env_steps", "eval_return", "success"])
        for c in cells:
            for seed, (rets, succ) in enumerate(zip(c["returns"], c["success"])):
                for step, r, s in zip(c["steps"], rets, succ):
                    w.writerow([c["variant"], c["probe"], seed, int(step), f"{r:.6f}", int(s)])
    _plot(cells, out / "success.png")
    provenance = dict(
        command="python -m experiments.probes " + " ".join(argv), started=started,
        written=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), commit=commit,
        versions=versions(), cpu_count=os.cpu_count(), scale=SCALE, args={k: str(v) for k, v in vars(args).items()},
        cells=[dict(variant=c["variant"], probe=c["probe"], seeds=int(c["success"].shape[0]), tol=c["tol"],
                    success_return=c["threshold"], wall_s=round(c["wall_s"], 1),
                    final_check=dict(mismatches=c["final_mismatches"],
                                     note="seeds whose final action's distance test disagrees with the return test"),
                    final_actions=np.round(c["final_actions"], 4).tolist(),
                    config=c["config"].to_dict()) for c in cells])
    (out / "provenance.json").write_text(json.dumps(provenance, indent=1) + "\n")


def _plot(cells: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    probes = list(dict.fromkeys(c["probe"] for c in cells))
    fig, axes = plt.subplots(1, len(probes), figsize=(4.2 * len(probes), 3.4), squeeze=False)
    for ax, probe in zip(axes[0], probes):
        for c in (c for c in cells if c["probe"] == probe):
            k, n = c["success"].sum(axis=0), c["success"].shape[0]
            bounds = np.array([wilson(int(ki), n) for ki in k])
            line, = ax.plot(c["steps"], k / n, label=c["variant"])
            ax.fill_between(c["steps"], bounds[:, 0], bounds[:, 1], color=line.get_color(), alpha=0.15)
        ax.set(title=probe, xlabel="interactions", ylim=(-0.02, 1.02))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fraction of seeds at the global optimum")
    axes[0][-1].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = tyro.cli(Args, args=argv)
    unknown = sorted(set(args.variants) - set(VARIANTS)) + sorted(set(args.probes) - set(TOLERANCE))
    if unknown:
        raise SystemExit(f"probes: error: unknown variant/probe {', '.join(unknown)}; variants: "
                         f"{', '.join(VARIANTS)}; probes: {', '.join(TOLERANCE)}")
    for v in args.variants:  # every config is checked before anything compiles
        for p in args.probes:
            config_for(v, p, args)
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    commit = git_commit()  # the code that runs, taken before anything trains
    cells = []
    for probe in args.probes:
        for variant in args.variants:
            cells.append(run_cell(variant, probe, args))
            c = cells[-1]
            print(f"{probe} {variant}: found at the end by {int(c['success'][:, -1].sum())}/{args.seeds} seeds "
                  f"({c['wall_s']:.0f} s)", flush=True)
            write_outputs(cells, args, argv, started, commit)


if __name__ == "__main__":
    main()
