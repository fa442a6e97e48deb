"""The GPU evidence as one resumable queue: every run the project still owes, most valuable first.

    python -m experiments.gpu_queue --time-limit 540 --restore results/queue.tgz --archive $OUT/queue.tgz
    python -m experiments.gpu_queue --status                      # what is done, partway, next
    python -m experiments.gpu_queue --restore queue.tgz --state /tmp/q --status   # read an archive

Each call runs the next unfinished cells of ``cells()`` (below: a line or two each, most valuable first)
until ``--time-limit`` seconds after it started, then writes the state folder (``--state``,
default ``results/gpu_queue``: ``queue.json`` and one data folder per cell under ``cells/``) as one
``--archive`` .tgz, also when the time limit stopped it. The next call, on a warm machine, goes on
from the folder it finds; on a bare one, ``--restore`` unpacks the last archive first (a missing
archive file is no error, so the first call can use the same line; an archive no newer than the
folder is left alone, so a warm machine keeps its larger state).

Why it is built this way (the GPU machine's limits):

* A command runs at most 10 minutes, the wheels install takes some of it, and the archive must be
  written before the end: the default time limit is 540 s and ``--reserve`` keeps the last 25 s
  for the archive. A cell is a subprocess with the time left as its timeout; a cell that can stop
  between chunks (``chunks``: the locomotion and width runs, ``--max-chunks``) is given as many
  chunks as its measured (or predicted) chunk time fits, so it stops cleanly after a checkpoint;
  a sweep keeps every finished member's file, so a sweep cut off goes on with the others.
* The machine is usually bare at the start, and what travels to it is the working tree, at most
  64 MiB, mostly wheels; what comes back is at most 8 files of at most 16 MiB each. So the
  archive holds finished results (CSV, JSON, tables, logs, small policies; any file over
  ``--file-cap-mib`` is left out and listed in ``archive.json``) and the partway checkpoints of a
  cell only while they total at most ``--checkpoint-cap-mib``. A training state with its replay
  buffer (about 0.1 GB a seed for hopper) never fits: such a cell goes on only on the same warm
  machine, and on a bare one starts again (``--status`` says which).
* So the cells are cut small where the scripts allow it: a sweep per file, the maze experiment
  per method, the locomotion table per (task, method), the width study per (width, method), the
  benchmarks per part. The report cells that join them run last in their group and are cheap.
* Everything runs on one card at one matmul precision (``--matmul-precision``, default highest:
  float32 matmuls, no TF32), passed to every script as ``JAX_DEFAULT_MATMUL_PRECISION`` and as a
  flag where a script takes one. Each cell's ``queue_provenance.json`` records per call the card
  (nvidia-smi, or ``cpu``), the precision, the library versions, the commit and the command;
  ``--status`` flags a cell that ran on more than one kind of card.
* A cell killed at the time limit twice without finishing anything more, each time with most of
  a call to itself, is marked stuck (one piece of it does not fit a call: make it smaller) and
  the queue goes on with the next; a cell whose command fails is marked failed (its log is
  ``cells/<name>/log.txt``; ``--retry-failed``). The log of every cell is in the archive.
* Cells that need code not merged yet (the library's ``sac``, the authors' perturbation network)
  are listed with what they need and skipped until it exists.

Predicted costs are seconds on one H100 from the timings in docs/performance.md and
docs/data/locomotion-40envs (compile included); they only decide what to start in the time left,
and a measured chunk time replaces them once a cell has run.

The order: first hopper and walker2d at the authors' update ratio, ZOSPI as the authors ran it
beside TD3 of the same critic updates, actor steps and target updates (TD3 with its actor on every
update, as ZOSPI's), and TD3 at one update per interaction; then the maze block (the ZOSPI-UCB
grids, Figure 2); then the locomotion tables with the peers at 10 seeds; then the rest (the width
study, Figure 3, the benchmarks). A cell whose training state cannot travel and that needs more
than one call (``long`` in ``--status``: the authors' ratio runs, 8 envs with 80 updates per
vectorised step since one env costs ~7.8 ms a physics step, i.e. 10 updates per interaction at an
eighth of the physics time; halfcheetah at 10 seeds; width 8) starts only with ``--long``, and
with ``--time-available`` only while that time holds every call it needs in a row
(``calls_needed``): on a bare next machine it would start again and take every call's time from
the cells after it. A long cell partway on a warm machine goes on under the same rule. These cells
cannot be cut into pieces that travel: a population's seeds cost about what one seed costs on a
card, and a cut by steps leaves a replay buffer of about 0.1 GB a seed behind.
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Literal

import tyro

from zospi_jax.storage.files import write_json, written

ROOT = Path(__file__).resolve().parents[1]
STEPS = 300_000
LOCO_CHECKPOINTS = ("runs/*/checkpoints/*", "runs/*-state/*", "envs-*/runs/*/checkpoints/*", "envs-*/runs/*-state/*")
KEEP_ALWAYS = ("log.txt", "queue_provenance.json")


# --- cells ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Call:
    """What an in-process cell (``Cell.run``) gets: its folder, the state folder, the clock."""

    out: Path
    state: Path
    max_chunks: int
    clock: Callable[[], float]
    deadline: float


@dataclass(frozen=True)
class Cell:
    """One unit of the queue: a command (``python -m ...``) or a Python callable, and its folder
    ``cells/<name>/`` (``{out}`` in the command; ``{precision}``, ``{cache}`` and ``{state}`` too)."""

    name: str
    description: str
    command: tuple[str, ...] | Callable[[Path], tuple[str, ...]] = ()
    """The argv after ``python -m``, or a function of the state folder returning it."""
    cost_s: float = 60.0
    """Predicted seconds on one H100 for the whole cell, compile included."""
    done: Callable[[Path], bool] = lambda out: False
    """Whether the cell folder holds the finished result."""
    units: Callable[[Path], tuple[int, int]] = lambda out: (0, 0)
    """(finished, total) pieces in the folder: chunks, seeds or sweep members."""
    chunks: int = 0
    """> 0: the command stops between chunks when given ``--max-chunks N`` (and goes on later)."""
    compile_s: float = 0.0
    """Seconds of each call that are not chunks (start, compile, report)."""
    checkpoints: tuple[str, ...] = ()
    """Globs (in the folder) of partway training state: archived only under the cap."""
    travels: bool = True
    """Its partway state fits the archive, so a bare machine goes on with it too (False: a
    training state with its replay buffer)."""
    needs: Callable[[], str | None] = lambda: None
    """``None`` when the code the cell runs exists, else what it needs."""
    after: tuple[str, ...] = ()
    """Cells whose results this one reads (done, or skipped for a need)."""
    prepare: Callable[[Path, Path], None] | None = None
    """Run before the command with (state folder, cell folder): copies inputs, writes choices."""
    run: Callable[[Call], None] | None = None
    """In-process instead of a command (cheap report steps, tests)."""


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_file_done(rel: str) -> Callable[[Path], bool]:
    return lambda out: bool((_json(out / rel) or {}).get("complete"))


def run_file_units(rel: str, seeds_are_chunks: bool = False) -> Callable[[Path], tuple[int, int]]:
    def units(out: Path) -> tuple[int, int]:
        run = _json(out / rel) or {}
        if seeds_are_chunks:
            return len(run.get("returns", [])), int((run.get("settings") or {}).get("seeds", 0))
        return len(run.get("steps", [])), int(run.get("num_chunks", 0))
    return units


def files_done(*rels: str) -> Callable[[Path], bool]:
    return lambda out: all((out / r).is_file() for r in rels)


def sweep_units(out: Path) -> tuple[int, int]:
    plan = _json(out / "plan.json") or []
    return len(list((out / "members").glob("*.csv"))) if plan else 0, len(plan)


def algo_choices() -> tuple[str, ...]:
    """The algorithms the library registers (``zospi algos``)."""
    from zospi_jax.algos import algorithm_names

    return algorithm_names()


def needs_sac(script: Literal["maze", "locomotion"]) -> Callable[[], str | None]:
    """The library's SAC: ``sac`` among Config.algo's choices, and the script running it as its own
    (maze_experiment's ``sac`` is brax's SAC until it is among its PROJECT_METHODS)."""
    def check() -> str | None:
        if "sac" not in algo_choices():
            return "needs algo 'sac' registered (zospi algos)"
        if script == "maze":  # locomotion's --algos are every registered algorithm
            from experiments import maze_experiment
            if "sac" not in maze_experiment.PROJECT_METHODS:
                return "needs 'sac' among maze_experiment.PROJECT_METHODS (its 'sac' is brax's until then)"
        return None
    return check


def needs_perturbation() -> str | None:
    """The authors' ZOSPI has a perturbation network: the zospi setting ``perturb_phi``, which
    the ``authors`` preset sets above 0."""
    from zospi_jax.algos import get_algorithm
    from zospi_jax.config import Config

    settings = get_algorithm("zospi").settings
    if settings is None or "perturb_phi" not in {f.name for f in dataclasses.fields(settings)}:
        return "needs the perturbation network (the zospi setting perturb_phi)"
    if Config.from_preset("authors").algo_settings.perturb_phi <= 0:
        return "needs the authors preset to set perturb_phi"
    return None


def cell_dir(state: Path, name: str) -> Path:
    return state / "cells" / name


def best_ucb_setting(sweep: Path) -> dict[str, Any]:
    """The setting of a finished ZOSPI-UCB sweep with the highest mean final evaluation return over
    its seeds (the sweep reports no nearest-region fraction; maze_experiment measures that)."""
    plan = {m["id"]: m for m in _json(sweep / "plan.json")}
    last: dict[str, float] = {}
    for row in csv.DictReader((sweep / "results.csv").open()):
        last[row["member"]] = float(row["eval_return"])
    by_label: dict[str, list[float]] = {}
    for member, value in last.items():
        by_label.setdefault(plan[member]["label"], []).append(value)
    label = max(by_label, key=lambda k: sum(by_label[k]) / len(by_label[k]))
    swept = next(m["swept"] for m in plan.values() if m["label"] == label)
    means = {k: round(sum(v) / len(v), 3) for k, v in by_label.items()}
    return dict(label=label, setting=swept, mean_final_return=means[label], rule="highest mean final return",
                sweep=str(sweep.name), means=means)


def sweep_cell(name: str, file: str, cost_s: float, description: str) -> Cell:
    return Cell(name, description, ("zospi_jax.run.sweep", file, "--out", "{out}", "--no-progress"), cost_s,
                done=files_done("results.csv"), units=sweep_units)


MAZE = ("experiments.maze_experiment", "--out", "{out}", "--seeds", "5", "--no-figures",
        "--matmul-precision", "{precision}", "--compilation-cache", "{cache}")


def maze_cell(method: str, cost_s: float, description: str, **kw) -> Cell:
    return Cell(f"maze-{method}", description, kw.pop("command", (*MAZE, "--methods", method)), cost_s,
                done=files_done(f"runs/{method}.npz", f"runs/{method}.json"), **kw)


def ucb_command(state: Path) -> tuple[str, ...]:
    best = best_ucb_setting(cell_dir(state, "maze-ucb"))
    return (*MAZE, "--methods", "zospi_ucb", "--ucb-settings", *[f"{k}={v}" for k, v in best["setting"].items()])


def write_best_ucb(state: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "best_setting.json").write_text(json.dumps(best_ucb_setting(cell_dir(state, "maze-ucb")), indent=1))


MAZE_METHODS = ("zospi_ucb", "zospi", "td3", "ddpg", "sac")


def maze_report_inputs(state: Path, out: Path) -> None:
    """Every finished method's runs/<m>.npz and .json in one folder, and per_seed.csv: each seed's
    final return and nearest-region fraction."""
    import numpy as np

    (out / "runs").mkdir(parents=True, exist_ok=True)
    rows = [("method", "seed", "final_return", "nearest_region_fraction")]
    for method in MAZE_METHODS:
        src = cell_dir(state, f"maze-{method}") / "runs"
        if not (src / f"{method}.npz").is_file():
            continue
        for ext in ("npz", "json"):
            shutil.copy2(src / f"{method}.{ext}", out / "runs" / f"{method}.{ext}")
        run = np.load(src / f"{method}.npz")
        first = (_json(src / f"{method}.json") or {}).get("first_seed", 0)
        rows += [(method, first + i, float(r[-1]), float(f)) for i, (r, f) in enumerate(zip(run["returns"], run["fractions"]))]
    with (out / "per_seed.csv").open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def loco_cell(task: str, algo: str, seeds: int, cost_s: float, description: str, extra: tuple[str, ...] = (),
              name: str | None = None, **kw) -> Cell:
    rel = f"runs/{task}-{algo}.json"
    sac_brax = algo == "sac-brax"
    return Cell(name or f"{task}-{algo}", description,
                ("experiments.locomotion", "--out", "{out}", "--tasks", task, "--algos", algo, "--seeds", str(seeds),
                 "--steps", str(STEPS), "--checkpoint", "--resume", *extra),
                cost_s, done=run_file_done(rel), units=run_file_units(rel, sac_brax), chunks=seeds if sac_brax else 10,
                compile_s=0.0 if sac_brax else 90.0, checkpoints=LOCO_CHECKPOINTS, travels=sac_brax, **kw)


def copy_run_files(names: tuple[str, ...], sub: str = "runs") -> Callable[[Path, Path], None]:
    """Copies the run files (``<sub>/*.json``) of the cells ``names`` into one folder."""
    def prepare(state: Path, out: Path) -> None:
        for name in names:
            for path in cell_dir(state, name).glob(f"{sub}/*.json"):
                target = out / path.relative_to(cell_dir(state, name))
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, target)
    return prepare


LOCO_ALGOS = {"zospi": (1.0, "ZOSPI"), "td3": (0.8, "TD3"), "td3-rejax": (1.0, "rejax's TD3"),
              "sac": (1.0, "the library's SAC"), "sac-brax": (4.0, "brax's SAC, seeds one after another")}
# 40 envs, 300k steps, 10 seeds vmapped on one card: ZOSPI took 360-500 s for 5 seeds on an H200.
LOCO_COST = {"hopper": 420, "walker2d": 500, "halfcheetah": 560, "ant": 260, "humanoid": 300}


def table_cells(task: str) -> list[Cell]:
    """One task at 300k steps, 10 seeds, 40 envs (one update per interaction), every method
    its own cell, then the task's table from all of them."""
    cells = [loco_cell(task, algo, 10, LOCO_COST[task] * factor, f"{task}, {label}: 300k steps, 10 seeds, 40 envs",
                       needs=needs_sac("locomotion") if algo == "sac" else (lambda: None))
             for algo, (factor, label) in LOCO_ALGOS.items()]
    names = tuple(c.name for c in cells)
    return cells + [Cell(f"{task}-table", f"{task}: the table of every method above (locomotion --report-only)",
                         ("experiments.locomotion", "--out", "{out}", "--report-only"), 30,
                         done=files_done("table.md"), after=names, prepare=copy_run_files(names))]


AUTHORS = "8 envs with 80 updates per vectorised step: 10 updates per interaction at an eighth of one env's physics time"


def authors_cells(task: str) -> list[Cell]:
    """The authors' update ratio (batch 25, 10 updates per interaction), matched: ZOSPI as the
    authors ran it (its actor on every critic update, its targets every 2) beside TD3 with the
    same critic updates, actor steps and target updates (its actor on every update too), and TD3
    at one update per interaction. None of them can be cut into pieces that travel: the 5 seeds
    are one vmapped population whose cost hardly depends on how many seeds it holds, so a cell of
    one seed costs nearly what the cell costs; and a cut by steps leaves a replay buffer behind."""
    authors = ("--preset", "authors", "--num-envs", "8", "--updates-per-step", "80")
    return [
        loco_cell(task, "zospi", 5, 1000, f"{task}, ZOSPI at the authors preset (batch 25, perturbation network), {AUTHORS}",
                  authors, name=f"{task}-zospi-authors", needs=needs_perturbation),
        loco_cell(task, "td3", 5, 900, f"{task}, TD3 at the same batch 25, update ratio, actor steps (its actor on every "
                  f"update) and target updates as the authors' ZOSPI, {AUTHORS}",
                  (*authors, "--algo-kwargs", "actor_every=1"), name=f"{task}-td3-matched"),
        loco_cell(task, "td3", 5, 600, f"{task}, TD3 as in the locomotion table (batch 256, one update per "
                  "interaction) at 8 envs", ("--num-envs", "8"), name=f"{task}-td3-1update"),
    ]


def width_cell(width: int, algo: str, cost_s: float) -> Cell:
    rel = f"envs-{width}/runs/hopper-{algo}.json"
    return Cell(f"width-{width}-{algo}", f"width study: hopper, {algo}, {width} envs, 307,200 steps, 5 seeds",
                ("experiments.width_study", "--out", "{out}", "--widths", str(width), "--algos", algo,
                 "--seeds", "5", "--checkpoint", "--resume"), cost_s, done=run_file_done(rel),
                units=run_file_units(rel), chunks=10, compile_s=90.0, checkpoints=LOCO_CHECKPOINTS, travels=False)


WIDTHS = {8: (700, 600), 40: (360, 300), 128: (220, 170), 512: (160, 130)}


def fig3_table(call: Call) -> None:
    from experiments.fig3_walker2d import finals, table

    scores, steps = finals(cell_dir(call.state, "fig3-sweep") / "results.csv")
    call.out.mkdir(parents=True, exist_ok=True)
    (call.out / "fig3.md").write_text(table(scores, steps))


BENCH = ("--precision", "{precision}", "--out")


def cells() -> list[Cell]:
    """The queue, most valuable first (one line a cell)."""
    maze_names = tuple(f"maze-{m}" for m in MAZE_METHODS)
    width_names = tuple(f"width-{w}-{a}" for w in WIDTHS for a in ("zospi", "td3"))
    return [
        # 1. hopper and walker2d at the authors' update ratio, ZOSPI beside TD3 of the same critic
        # updates, actor steps and target updates, and TD3 at one update per interaction
        *authors_cells("hopper"), *authors_cells("walker2d"),
        # 2. the maze re-test of "only ZOSPI-UCB finds the nearest-region policy"
        sweep_cell("maze-ucb-prune", "experiments/sweeps/maze_ucb_prune.yaml", 240, "ZOSPI-UCB grid, 60k steps, 2 seeds (32 members)"),
        sweep_cell("maze-ucb", "experiments/sweeps/maze_ucb.yaml", 800, "ZOSPI-UCB grid at the paper's 300k, 5 seeds (80 members)"),
        # Figure 2 with the best UCB setting (the highest mean final return of maze-ucb), 5 seeds each
        maze_cell("zospi_ucb", 200, "ZOSPI-UCB at the best maze-ucb setting (highest mean final return)",
                  command=ucb_command, after=("maze-ucb",), prepare=write_best_ucb),
        maze_cell("zospi", 150, "plain ZOSPI (Config defaults), 300k, 5 seeds"),
        maze_cell("td3", 120, "TD3, 300k, 5 seeds"),
        maze_cell("ddpg", 120, "DDPG, 300k, 5 seeds"),
        maze_cell("sac", 150, "the library's SAC, 300k, 5 seeds", needs=needs_sac("maze")),
        Cell("maze-table", "Figure 2's table from the methods above and per_seed.csv (nearest-region fraction per seed)",
             ("experiments.maze_experiment", "--out", "{out}", "--report-only", "--no-figures"), 30,
             done=files_done("table.md", "per_seed.csv"), after=maze_names, prepare=maze_report_inputs),
        # 3. the locomotion table with the peers, 10 seeds, 40 envs
        *[cell for task in ("hopper", "walker2d", "halfcheetah", "ant", "humanoid") for cell in table_cells(task)],
        # 4. the rest: the width study on hopper
        *[width_cell(w, a, WIDTHS[w][i]) for w in WIDTHS for i, a in enumerate(("zospi", "td3"))],
        Cell("width-report", "the width study's figure data and table from every width above", ("experiments.width_study",
             "--out", "{out}", "--report-only"), 30, done=files_done("width.md"), after=width_names,
             prepare=copy_run_files(width_names, "envs-*/runs")),
        # Figure 3 on Walker2d
        sweep_cell("fig3-sweep", "experiments/sweeps/fig3_local_range_walker2d.yaml", 800,
                   "Figure 3: local-range ablation on walker2d, 100k steps, 5 seeds (30 members)"),
        Cell("fig3-table", "Figure 3's table beside the paper's", run=fig3_table, cost_s=5, done=files_done("fig3.md"),
             after=("fig3-sweep",)),
        # the update and overhead benchmarks of docs/performance.md on this card
        Cell("bench-updates", "ZOSPI against TD3 updates/s, batch x candidates grid, one agent",
             ("experiments.bench_updates", "--batch", "25", "256", "1024", "--candidates", "11", "101", "1001",
              "--population", "1", "--updates", "50", "--repeats", "3", *BENCH, "{out}/updates_pop1.json"), 300,
             done=files_done("updates_pop1.json")),
        Cell("bench-updates-pop64", "updates/s of a population of 64", ("experiments.bench_updates", "--batch", "256",
             "--candidates", "11", "101", "--population", "64", "--updates", "20", "--repeats", "2", *BENCH,
             "{out}/updates_pop64.json"), 200, done=files_done("updates_pop64.json")),
        Cell("bench-overhead", "the training step's overhead over bare physics, hopper and halfcheetah",
             ("experiments.bench", "--envs", "hopper", "halfcheetah", "--num-envs", "1024", "4096", "--iterations",
              "50", "--skip", "e2e", "profile", "--out", "{out}/overhead.json"), 300, done=files_done("overhead.json")),
    ]


# --- the state folder -------------------------------------------------------------------------
def load_state(state: Path) -> dict[str, Any]:
    return _json(state / "queue.json") or {"generation": 0, "calls": [], "cells": {}}


def save_state(state: Path, q: dict[str, Any]) -> None:
    write_json(state / "queue.json", q, indent=1)


def _utc() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def detect_card() -> str:
    """The cards as nvidia-smi names them, or ``cpu``."""
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=30, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "cpu"
    return "; ".join(line.strip() for line in out.splitlines() if line.strip()) or "cpu"


def library_versions() -> dict[str, str]:
    """Python's and the libraries' versions, read without starting JAX (the cells use the card)."""
    from platform import python_version

    from zospi_jax.storage.provenance import LIBRARIES

    out = {"python": python_version()}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _size(paths: list[Path]) -> int:
    return sum(p.stat().st_size for p in paths)


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []


def _is_checkpoint(rel: str, cell: Cell | None) -> bool:
    return cell is not None and any(fnmatch.fnmatch(rel, g) for g in cell.checkpoints)  # '*' spans folders


# --- status -----------------------------------------------------------------------------------
@dataclass
class Status:
    word: str
    """done, partway, next, long, waiting, needs, failed or stuck."""
    detail: str
    remaining_s: float = 0.0


def cell_status(cell: Cell, state: Path, q: dict[str, Any], by_name: dict[str, Cell], *,
                retry_failed: bool = False, budget: float = 515.0) -> Status:
    """Where ``cell`` stands; ``budget``: the seconds one call gives the cells."""
    rec = q["cells"].get(cell.name, {})
    out = cell_dir(state, cell.name)
    attempts = rec.get("attempts", [])
    cards = sorted({a["card"] for a in attempts})
    on = f"{sum(a['wall_s'] for a in attempts):.0f} s on {', '.join(cards)}" + (" (MIXED CARDS)" if len(cards) > 1 else "")
    if rec.get("finished"):
        return Status("done", on)
    need = cell.needs()
    if need:
        return Status("needs", need)
    if rec.get("failed") and not retry_failed:
        return Status("failed", f"exit {attempts[-1]['rc']}: see cells/{cell.name}/log.txt (--retry-failed)")
    if rec.get("stuck"):
        return Status("stuck", "cut twice with most of a call and nothing more finished: one piece does not fit a call")
    waits = []
    for dep in cell.after:
        s = cell_status(by_name[dep], state, q, by_name, retry_failed=retry_failed, budget=budget) if dep in by_name else None
        if s is not None and s.word not in ("done", "needs"):
            waits.append(f"{dep} ({s.word})")
    if waits:
        return Status("waiting", "waits for " + ", ".join(waits))
    finished, total = cell.units(out)
    left = 1.0 - (finished / total if total else 0.0)
    remaining = cell.cost_s * left
    here = any(_is_checkpoint(p.relative_to(out).as_posix(), cell) for p in _files(out))
    if not cell.travels and remaining > budget and not here:
        return Status("long", f"~{remaining:.0f} s: about {math.ceil(remaining / budget)} calls in a row on one warm "
                      "machine (its state does not travel): runs with --long", remaining)
    if attempts or finished:
        parts = f"{finished}/{total} finished" if total else "started"
        note = ""
        if rec.get("checkpoint_left_out_mib"):
            note = (f"; its checkpoint ({rec['checkpoint_left_out_mib']:.0f} MiB) is over the archive cap: goes on on "
                    "this machine only, a bare machine restarts it")
        return Status("partway", f"{parts}, {on}{note}; ~{remaining:.0f} s left", remaining)
    return Status("next", f"~{cell.cost_s:.0f} s predicted", remaining)


def status_text(queue: list[Cell], state: Path, q: dict[str, Any], retry_failed: bool = False,
                budget: float = 515.0) -> str:
    by_name = {c.name: c for c in queue}
    lines = [f"gpu queue {state} (generation {q['generation']}, {len(queue)} cells)"]
    counts: dict[str, int] = {}
    first_next = None
    for i, cell in enumerate(queue, 1):
        s = cell_status(cell, state, q, by_name, retry_failed=retry_failed, budget=budget)
        counts[s.word] = counts.get(s.word, 0) + 1
        if first_next is None and s.word in ("partway", "next"):
            first_next = cell.name
        lines.append(f"{s.word:<8} {i:>2} {cell.name:<24} {s.detail}")
    lines.append("summary: " + ", ".join(f"{k} {v}" for k, v in counts.items()) + f"; next: {first_next or 'nothing'}")
    return "\n".join(lines)


# --- archive ----------------------------------------------------------------------------------
def write_archive(path: Path, queue: list[Cell], state: Path, q: dict[str, Any], *, checkpoint_cap: float,
                  file_cap: float) -> dict[str, Any]:
    """The state folder as one .tgz: finished results, and partway checkpoints under the cap."""
    by_name = {c.name: c for c in queue}
    include: list[Path] = []
    left_out: list[dict[str, Any]] = []
    for folder in sorted((state / "cells").glob("*")) if (state / "cells").is_dir() else []:
        cell, rec = by_name.get(folder.name), q["cells"].setdefault(folder.name, {})
        files = _files(folder)
        rel = {p: p.relative_to(folder).as_posix() for p in files}
        ckpt = [p for p in files if _is_checkpoint(rel[p], cell)]
        rec.pop("checkpoint_left_out_mib", None)
        if rec.get("finished") or not ckpt:
            keep = [p for p in files if p not in ckpt]
        elif _size(ckpt) <= checkpoint_cap * 2**20:
            keep = files
        else:  # the partway state is too big to travel: only the record of the attempts does
            rec["checkpoint_left_out_mib"] = _size(ckpt) / 2**20
            keep = [p for p in files if rel[p] in KEEP_ALWAYS]
            left_out.append(dict(path=f"cells/{folder.name}", mib=round(_size(files) / 2**20, 2),
                                 why="partway checkpoint over --checkpoint-cap-mib: restarts on a bare machine"))
        for p in keep:
            if p.stat().st_size > file_cap * 2**20 and p not in ckpt:
                left_out.append(dict(path=p.relative_to(state).as_posix(), mib=round(p.stat().st_size / 2**20, 2),
                                     why="over --file-cap-mib"))
            else:
                include.append(p)
    save_state(state, q)
    manifest = dict(generation=q["generation"], written_utc=_utc(), left_out=left_out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with written(path) as tmp, tarfile.open(tmp, "w:gz") as tar:
        for name, text in (("queue.json", json.dumps(q, indent=1)), ("archive.json", json.dumps(manifest, indent=1))):
            info = tarfile.TarInfo(name)
            info.size, info.mtime = len(text.encode()), int(time.time())
            tar.addfile(info, io.BytesIO(text.encode()))
        for p in include:
            tar.add(p, arcname=p.relative_to(state).as_posix())
    manifest["mib"] = path.stat().st_size / 2**20
    return manifest


def restore(archive: Path, state: Path, say: Callable[[str], None]) -> None:
    """Unpacks ``archive`` into ``state`` unless the folder is as new (same or later generation)."""
    if not archive.is_file():
        say(f"restore: no archive at {archive}; going on from {state} as it is")
        return
    with tarfile.open(archive, "r:gz") as tar:
        archived = json.load(tar.extractfile("queue.json"))["generation"]
        local = load_state(state)["generation"]
        if local >= archived:
            say(f"restore: {state} is at generation {local}, the archive at {archived}: kept the folder")
            return
        if state.exists():
            shutil.rmtree(state)
        state.mkdir(parents=True)
        try:
            tar.extractall(state, filter="data")
        except TypeError:  # a Python without extraction filters
            tar.extractall(state)
    say(f"restore: {archive} (generation {archived}) unpacked into {state}")


# --- running ----------------------------------------------------------------------------------
def _fill(argv: tuple[str, ...], out: Path, state: Path, args: "Args") -> list[str]:
    values = {"{out}": str(out), "{state}": str(state), "{precision}": args.matmul_precision,
              "{cache}": str(args.compilation_cache)}
    filled = []
    for a in argv:
        for k, v in values.items():
            a = a.replace(k, v)
        filled.append(a)
    return filled


def _chunk_s(cell: Cell, rec: dict[str, Any]) -> float:
    """Seconds per chunk: the last call that finished chunks, else the prediction."""
    for a in reversed(rec.get("attempts", [])):
        if a.get("chunks_run", 0) > 0:
            return max(1.0, (a["wall_s"] - cell.compile_s) / a["chunks_run"])
    return max(1.0, (cell.cost_s - cell.compile_s) / cell.chunks)


def _child_env(args: "Args", card: str) -> dict[str, str]:
    env = dict(BASE_ENV)
    env.update(JAX_DEFAULT_MATMUL_PRECISION=args.matmul_precision, PYTHONUNBUFFERED="1", TQDM_MININTERVAL="30",
               JAX_COMPILATION_CACHE_DIR=str(args.compilation_cache))
    if ";" in card and "CUDA_VISIBLE_DEVICES" not in env:  # one card for every cell
        env["CUDA_VISIBLE_DEVICES"] = "0"
    return env


def _trim_log(log: Path, keep: int = 512 * 1024) -> None:
    if log.is_file() and log.stat().st_size > keep:
        data = log.read_bytes()[-keep:]
        log.write_bytes(b"[... earlier lines cut ...]\n" + data)


def attempt(cell: Cell, state: Path, q: dict[str, Any], args: "Args", *, clock: Callable[[], float], deadline: float,
            max_chunks: int, card: str, say: Callable[[str], None]) -> None:
    """Runs ``cell`` once (up to ``deadline``) and records the attempt in ``q``."""
    out = cell_dir(state, cell.name)
    out.mkdir(parents=True, exist_ok=True)
    rec = q["cells"].setdefault(cell.name, {})
    before = cell.units(out)[0]
    started, t0, rc, outcome, argv = _utc(), clock(), 0, "exited", []
    given = deadline - t0
    log = out / "log.txt"
    try:
        if cell.prepare is not None:
            cell.prepare(state, out)
        if cell.run is not None:
            argv = [f"{cell.run.__module__}.{cell.run.__qualname__}"]
            cell.run(Call(out, state, max_chunks, clock, deadline))
        else:
            argv = _fill(cell.command(state) if callable(cell.command) else cell.command, out, state, args)
            argv += ["--max-chunks", str(max_chunks)] if cell.chunks and max_chunks else []
            with log.open("a") as f:
                f.write(f"\n=== {started} generation {q['generation']}: python -m {' '.join(argv)}\n")
                f.flush()
                proc = subprocess.Popen([sys.executable, "-m", *argv], cwd=ROOT, stdout=f, stderr=subprocess.STDOUT,
                                        env=_child_env(args, card), process_group=0)  # its own group: killpg stops it whole
                try:
                    rc = proc.wait(timeout=max(1.0, deadline - clock()))
                except subprocess.TimeoutExpired:
                    outcome = "cut at the time limit"
                    os.killpg(proc.pid, signal.SIGTERM)
                    try:
                        rc = proc.wait(timeout=15)
                    except subprocess.TimeoutExpired:
                        os.killpg(proc.pid, signal.SIGKILL)
                        rc = proc.wait()
    except Exception as err:  # a cell's own failure is recorded, not the queue's
        rc, outcome = 1, "failed"
        with log.open("a") as f:
            f.write(f"\n=== {started}: {type(err).__name__}: {err}\n")
    _trim_log(log)
    after = cell.units(out)[0]
    finished = cell.done(out)
    if rc != 0 and outcome == "exited":
        outcome = "failed"
    record = dict(generation=q["generation"], start_utc=started, wall_s=round(clock() - t0, 1), rc=rc, outcome=outcome,
                  card=card, matmul_precision=args.matmul_precision, command=["python", "-m", *argv],
                  units_before=before, units_after=after, chunks_run=after - before if cell.chunks else 0,
                  max_chunks=max_chunks, given_s=round(given, 1))
    rec.setdefault("attempts", []).append(record)
    rec["finished"] = finished
    rec["failed"] = outcome == "failed" and not finished
    # stuck: twice cut (or failed) with nothing more finished although it had most of a call
    most = given >= 0.8 * (args.time_limit - args.reserve)
    rec["no_progress"] = 0 if (after > before or finished) else rec.get("no_progress", 0) + (outcome != "exited" and most)
    rec["stuck"] = rec["no_progress"] >= 2
    (out / "queue_provenance.json").write_text(json.dumps(dict(
        cell=cell.name, description=cell.description, finished=finished, commit=args.commit or _commit(),
        versions=library_versions(), attempts=rec["attempts"]), indent=1))
    save_state(state, q)
    tail = [line for line in log.read_text(errors="replace").splitlines()[-3:]] if log.is_file() and cell.run is None else []
    say(f"[{cell.name}] {outcome} (rc {rc}) after {record['wall_s']:.0f} s: {'finished' if finished else f'{after} pieces'}"
        + "".join(f"\n    | {line[:160]}" for line in tail))


def _commit() -> str:
    from zospi_jax.storage.provenance import git_commit

    return git_commit(ROOT) or "unknown (no git checkout here; pass --commit)"


@dataclass(frozen=True)
class Args:
    """The GPU queue's settings."""

    time_limit: float = 540.0
    """Seconds of wall clock from the start of this command; cells stop so that the archive is
    written by then."""
    state: Path = Path("results/gpu_queue")
    """The state folder: queue.json and cells/<name>/ (ignored by git)."""
    restore: Path | None = None
    """An archive of an earlier call to unpack first (skipped if missing or not newer than --state)."""
    archive: Path | None = None
    """Write the state folder here as one .tgz at the end (e.g. $OUT/queue.tgz)."""
    status: bool = False
    """Print what is done, partway and next, and run nothing."""
    matmul_precision: Literal["default", "high", "highest"] = "highest"
    """jax_default_matmul_precision of every cell."""
    reserve: float = 25.0
    """Seconds kept at the end of the time limit for the archive."""
    checkpoint_cap_mib: float = 2.0
    """A partway cell's checkpoints go into the archive only up to this size in all."""
    file_cap_mib: float = 1.0
    """Result files larger than this stay out of the archive (listed in its archive.json)."""
    only: tuple[str, ...] = ()
    """Run only these cells (names as --status lists them)."""
    retry_failed: bool = False
    """Run failed cells again."""
    long: bool = False
    """Also start the cells that need several calls in a row on one warm machine (their training
    state does not fit the archive); make the next call at once, with --long again."""
    commit: str | None = None
    """The commit to record (default: git's, where the checkout is a git repository)."""
    time_available: float | None = None
    """Seconds of GPU machine time you can still spend on this call and the ones after it: a cell
    whose state does not travel and that needs more calls than this one starts only while all of
    them fit in it (``calls_needed``); None: no such check."""
    call_overhead: float = 90.0
    """Seconds a call costs beyond ``--time-limit`` (copying files to and from the machine, the
    wheels install, the machine kept between two calls), for ``--time-available``."""
    compilation_cache: Path = Path("/tmp/zospi-jax-cache")
    """jax's persistent compilation cache for every cell (helps on a warm machine)."""


BASE_ENV = dict(os.environ)
"""The cells' environment: as this command got it (before JAX_PLATFORMS is set below)."""


def calls_needed(remaining_s: float, left_s: float, budget_s: float) -> int:
    """Calls in a row a cell of ``remaining_s`` needs: this one (``left_s`` of it left), then
    whole calls of ``budget_s`` each."""
    return 1 + max(0, math.ceil((remaining_s - left_s) / budget_s))


def fits_time_available(cell: Cell, remaining_s: float, left_s: float, args: Args) -> tuple[bool, str]:
    """Whether ``cell`` may start under ``--time-available``: a cell whose state travels may always
    start (a cut-off piece goes on anywhere); one whose state does not, only while the calls it
    needs in a row fit that time."""
    if args.time_available is None or cell.travels or remaining_s <= left_s:
        return True, ""
    budget = args.time_limit - args.reserve
    calls = calls_needed(remaining_s, left_s, budget)
    need = calls * (args.time_limit + args.call_overhead)
    if need <= args.time_available:
        return True, ""
    return False, (f"needs {calls} calls in a row on one warm machine (~{need:.0f} s of machine time), "
                   f"{args.time_available:.0f} s available")


def run_queue(queue: list[Cell], args: Args, *, clock: Callable[[], float] = time.monotonic,
              say: Callable[[str], None] = print) -> dict[str, Any]:
    """One call: restore, run cells until the time limit, archive. Returns queue.json's content."""
    start = clock()
    budget = args.time_limit - args.reserve
    deadline = start + budget
    state = args.state.resolve()
    if args.restore is not None:
        restore(args.restore, state, say)
    q = load_state(state)
    if args.status:
        say(status_text(queue, state, q, args.retry_failed, budget))
        return q
    q["generation"] += 1
    card = detect_card()
    q["calls"].append(dict(generation=q["generation"], start_utc=_utc(), card=card, time_limit=args.time_limit))
    save_state(state, q)
    say(status_text(queue, state, q, args.retry_failed, budget))
    by_name = {c.name: c for c in queue}
    ran = False
    for cell in queue:
        if args.only and cell.name not in args.only:
            continue
        s = cell_status(cell, state, q, by_name, retry_failed=args.retry_failed, budget=budget)
        if s.word not in ("next", "partway") and not (s.word == "long" and args.long):
            continue
        left = deadline - clock()
        if left <= 1:
            break
        fits, why = fits_time_available(cell, s.remaining_s or cell.cost_s, left, args)
        if not fits:
            say(f"[{cell.name}] not started: {why}")
            continue
        max_chunks = 0
        if cell.chunks:
            max_chunks = max(0, int((left - cell.compile_s) // _chunk_s(cell, q["cells"].get(cell.name, {}))))
            if max_chunks < 1 and ran:
                say(f"[{cell.name}] not started: one chunk (~{_chunk_s(cell, q['cells'].get(cell.name, {})):.0f} s) "
                    f"does not fit the {left:.0f} s left")
                continue
            max_chunks = max(1, max_chunks)
        elif s.remaining_s > left and ran:
            say(f"[{cell.name}] not started: ~{s.remaining_s:.0f} s predicted, {left:.0f} s left")
            continue
        say(f"[{cell.name}] start: {cell.description}" + (f" (at most {max_chunks} chunks)" if max_chunks else ""))
        q["cells"].setdefault(cell.name, {})["failed"] = False
        attempt(cell, state, q, args, clock=clock, deadline=deadline, max_chunks=max_chunks, card=card, say=say)
        ran = True
    if args.archive is not None:
        manifest = write_archive(args.archive, queue, state, q, checkpoint_cap=args.checkpoint_cap_mib,
                                 file_cap=args.file_cap_mib)
        say(f"archive: {args.archive} ({manifest['mib']:.2f} MiB, generation {q['generation']}); left out: "
            + ("; ".join(f"{x['path']} ({x['mib']} MiB, {x['why']})" for x in manifest["left_out"]) or "nothing"))
    else:
        save_state(state, q)
    say(status_text(queue, state, q, args.retry_failed, budget))
    return q


def main(argv: list[str] | None = None, queue: list[Cell] | None = None,
         clock: Callable[[], float] = time.monotonic) -> int:
    args = tyro.cli(Args, args=argv, description=__doc__)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")  # this process never takes the card from the cells
    run_queue(cells() if queue is None else queue, args, clock=clock)
    return 0


if __name__ == "__main__":
    sys.exit(main())
