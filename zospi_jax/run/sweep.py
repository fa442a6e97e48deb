"""Sweeps from a YAML file: ``zospi sweep FILE`` (or ``python -m zospi_jax.run.sweep FILE``).

A sweep file names a base config, the settings to vary and the seeds::

    name: lr_sweep                # default: the file's stem
    base: {env_kwargs: {size: 8}} # Config fields; or base_file: a YAML/JSON config (relative to this file)
    seeds: 3                      # an int n (seeds 0..n-1) or a list of seeds
    grid:                         # cross product of lists
      local_std: [0.1, 0.3]
    random:                       # n random settings, each crossed with the grid
      n: 4
      seed: 0
      fields:
        actor_lr: {low: 1.0e-4, high: 1.0e-2, log: true}
        n_local: {choices: [8, 16]}
    variants:                     # named overrides, each crossed with the grid and the draws
      - {label: default}               # the base algorithm
      - {label: other, algo: OTHER}
    max_population: 64            # members per compiled call (0: a whole group at once)

Members are settings x seeds. Members that share every static field (``STATIC_FIELDS``) are
trained together by ``population.train_group``, one compiled call each (split into calls of
at most ``max_population``). The results folder holds:

* ``plan.json``: every member's id, label, seed and swept values; ``configs/<id>.json``: its
  resolved config;
* ``members/<id>.csv``: its evaluations, written (atomically) as soon as its call returns: a
  rerun skips members whose file exists, so an interrupted sweep resumes where it stopped;
* ``results.csv``: the tidy table, one row per member and evaluation, rebuilt from the
  member files in plan order; ``calls.jsonl``: one line per compiled call (members, seconds);
* ``summary.png``: final return against the swept value (mean and std over seeds, every seed
  as a dot) and ``curves.png``: the learning curves, mean over seeds per setting.

Multi-host: pass ``--coordinator HOST:PORT --num-processes N --process-id I`` to every
process (see ``docs/populations.md``); each trains and writes the members it owns, and
process 0 writes ``results.csv`` and the figures once all have finished.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tyro

from zospi_jax.storage import files
from zospi_jax.config import Config, ConfigError, check_env

SWEEP_KEYS = ("name", "base", "base_file", "seeds", "grid", "random", "variants", "max_population")
MEMBER_FIELDS = ("env_steps", "eval_return", "eval_return_std", "train_return", "critic_loss", "actor_loss", "q_mean")


@dataclass(frozen=True)
class Member:
    """One run of the sweep."""

    id: str
    label: str
    """The setting, without the seed (e.g. ``other local_std=0.3``)."""
    seed: int
    swept: dict[str, Any]
    """The values of every field the sweep varies (variants' fields included)."""
    config: Config


@dataclass(frozen=True)
class Sweep:
    name: str
    members: list[Member]
    swept_fields: list[str]
    max_population: int


def _err(message: str) -> ConfigError:
    return ConfigError(f"sweep file: {message}")


def _seeds(value) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return list(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) for s in value):
        return value
    raise _err(f"seeds must be a positive integer or a non-empty list of integers, got {value!r}")


def _random_settings(spec) -> list[dict[str, Any]]:
    if not isinstance(spec, dict) or set(spec) - {"n", "seed", "fields"} or "fields" not in spec:
        raise _err("random must be a mapping with n, seed (optional) and fields")
    n, rng = spec.get("n", 1), np.random.default_rng(spec.get("seed", 0))
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise _err(f"random n must be a positive integer, got {n!r}")
    draws: list[dict[str, Any]] = [{} for _ in range(n)]
    for name, dist in spec["fields"].items():
        if not isinstance(dist, dict):
            raise _err(f"random field {name!r} needs {{low, high[, log]}} or {{choices}}, got {dist!r}")
        if "choices" in dist:
            values = [dist["choices"][i] for i in rng.integers(len(dist["choices"]), size=n)]
        elif {"low", "high"} <= set(dist):
            low, high = float(dist["low"]), float(dist["high"])
            if dist.get("log", False):
                values = list(np.exp(rng.uniform(np.log(low), np.log(high), size=n)))
            else:
                values = list(rng.uniform(low, high, size=n))
            values = [float(v) for v in values]
        else:
            raise _err(f"random field {name!r} needs {{low, high[, log]}} or {{choices}}, got {dist!r}")
        for d, v in zip(draws, values):
            d[name] = v
    return draws


def _fmt(value) -> str:
    """For labels: 4 significant digits."""
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _cell(value) -> str:
    """For the CSV: floats in full (shortest round-trip repr), widths as 64-64."""
    if isinstance(value, tuple):
        return "-".join(map(str, value))
    return repr(value) if isinstance(value, float) else str(value)


def _changed(base: Config, changes: dict[str, Any]) -> Config:
    """``base`` with a sweep file's ``changes`` (plain values; ``Config.merged``): a change of
    ``algo`` keeps the base's settings that the new algorithm declares; a setting the member's
    algorithm does not declare, given in ``changes``, is an error."""
    return base.merged(changes)


def load_sweep(path: str | Path) -> Sweep:
    """Parses and resolves a sweep file into its members (every config validated).

    Raises:
        ConfigError: naming the bad key or value.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise _err(f"{str(path)!r} does not exist")
    try:
        spec = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise _err(f"{str(path)!r} is not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(spec, dict):
        raise _err("the top level must be a mapping")
    unknown = sorted(set(spec) - set(SWEEP_KEYS))
    if unknown:
        raise _err(f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SWEEP_KEYS)}")
    base = Config.from_file(path.parent / spec["base_file"]) if "base_file" in spec else Config()
    base = _changed(base, spec.get("base") or {})
    seeds = _seeds(spec.get("seeds", 1))
    grid = spec.get("grid") or {}
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise _err("grid must map field names to non-empty lists")
    grid_settings = [dict(zip(grid, vs)) for vs in itertools.product(*grid.values())]
    draws = _random_settings(spec["random"]) if "random" in spec else [{}]
    variants = spec.get("variants") or [{}]
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise _err("variants must be a list of mappings")
    swept_fields: list[str] = []
    members: list[Member] = []
    for v_idx, variant in enumerate(variants):
        variant = dict(variant)
        variant_label = str(variant.pop("label", "" if len(variants) == 1 else f"variant{v_idx}"))
        for g, d in itertools.product(grid_settings, draws):
            changes = {**variant, **g, **d}
            for name in changes:
                if name == "seed":
                    raise _err("seeds go under seeds:, not in grid, random or variants")
                if name not in swept_fields:
                    swept_fields.append(name)
            label = " ".join([variant_label] * bool(variant_label) + [f"{k}={_fmt(v)}" for k, v in {**g, **d}.items()])
            setting = len(members) // len(seeds)
            for seed in seeds:
                config = _changed(base, {**changes, "seed": seed})
                members.append(Member(f"s{setting:03d}-seed{seed}", label or "base", seed, changes, config))
    for config in {(m.config.env, m.config.env_kwargs): m.config for m in members}.values():
        check_env(config)  # an unregistered env or a setting it does not take, before any training
    labels = [m.label for m in members]
    if len(set(labels)) * len(seeds) != len(labels):
        raise _err("two settings have the same label; give the variants distinct labels")
    max_population = spec.get("max_population", 0)
    if not isinstance(max_population, int) or max_population < 0:
        raise _err(f"max_population must be an integer >= 0, got {max_population!r}")
    return Sweep(str(spec.get("name", path.stem)), members, swept_fields, max_population)


# --- files ------------------------------------------------------------------------------------
def _plan(sweep: Sweep) -> list[dict[str, Any]]:
    return [{"id": m.id, "label": m.label, "seed": m.seed, "swept": m.swept} for m in sweep.members]


def _member_csv(metrics: dict[str, np.ndarray]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(MEMBER_FIELDS)
    writer.writerows(zip(*[[repr(float(x)) for x in metrics[k]] for k in MEMBER_FIELDS]))
    return out.getvalue()


def _read_member(out: Path, member: Member) -> list[list[str]]:
    return list(csv.reader((out / "members" / f"{member.id}.csv").open()))[1:]


def _swept_value(config: Config, name: str) -> Any:
    """A swept name's value in ``config``: a field's, or the algorithm's setting of that name
    ("" where the member's algorithm has no such setting)."""
    if name in {f.name for f in dataclasses.fields(Config)}:
        return getattr(config, name)
    return getattr(config.algo_settings, name, "") if config.algo_settings is not None else ""


def write_results(sweep: Sweep, out: Path) -> Path:
    """Rebuilds ``results.csv`` from the member files (plan order) and draws the figures."""
    header = ["member", "label", "seed", *sweep.swept_fields, *MEMBER_FIELDS]
    rows = []
    for m in sweep.members:
        fixed = [m.id, m.label, m.seed, *[_cell(_swept_value(m.config, f)) for f in sweep.swept_fields]]
        rows.extend(fixed + row for row in _read_member(out, m))
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
    try:
        _plot(sweep, out)
    except ImportError:  # no matplotlib (a GPU machine's bare stack): results.csv holds everything to plot later
        print("sweep: matplotlib is not installed; figures skipped", file=sys.stderr)
    return out / "results.csv"


def _plot(sweep: Sweep, out: Path) -> None:
    from zospi_jax.analysis import plotting

    curves: dict[str, list[np.ndarray]] = {}
    finals: dict[str, list[float]] = {}
    steps = None
    for m in sweep.members:
        values = np.array(_read_member(out, m), float)
        steps = values[:, 0]
        curves.setdefault(m.label, []).append(values[:, 1])
        finals.setdefault(m.label, []).append(float(values[-1, 1]))
    plotting.plot_curves(curves, steps, out / "curves.png", title=f"sweep {sweep.name}")
    first: dict[str, Member] = {}
    for m in sweep.members:
        first.setdefault(m.label, m)
    numeric_x = None
    if len(sweep.swept_fields) == 1:
        field = sweep.swept_fields[0]
        xs = [first[label].swept[field] for label in finals]
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs):
            numeric_x = (field, xs)
    plot_summary(finals, out / "summary.png", title=f"sweep {sweep.name}: final evaluation return",
                 numeric_x=numeric_x)


def plot_summary(finals: dict[str, list[float]], path: Path, *, title: str,
                 numeric_x: tuple[str, list[float]] | None = None) -> None:
    """Final return per setting: mean and std over seeds as an error bar, each seed a dot.

    Args:
        finals: setting label -> final evaluation return of each seed.
        path: the PNG to write.
        title: the figure title.
        numeric_x: (field, value per setting) to place settings on a numeric axis (log scale
            when the values span more than a decade); otherwise one tick per label.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(finals)
    xs = np.asarray(numeric_x[1], float) if numeric_x else np.arange(len(labels), dtype=float)
    means = np.array([np.mean(finals[k]) for k in labels])
    stds = np.array([np.std(finals[k]) for k in labels])
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(labels) + 2), 4))
    for x, label in zip(xs, labels):
        ax.plot(np.full(len(finals[label]), x), finals[label], ".", color="0.6", ms=4)
    ax.errorbar(xs, means, yerr=stds, fmt="o-" if numeric_x else "o", capsize=4, color="C0",
                label="mean +- std over seeds")
    if numeric_x:
        ax.set_xlabel(numeric_x[0])
        if xs.min() > 0 and xs.max() / xs.min() > 10:
            ax.set_xscale("log")
    else:
        ax.set_xticks(xs, labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("final evaluation return")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- running ----------------------------------------------------------------------------------
def plan_calls(sweep: Sweep, owned: list[int]) -> list[list[int]]:
    """The compiled calls: members grouped by static fields, at most ``max_population`` each.

    Planned over every owned member, done or not, so that a resumed sweep runs the missing
    calls with the same members as the first run would have (same batch, same floats).
    """
    from zospi_jax.run.population import group_members

    configs = [sweep.members[i].config for i in owned]
    calls = []
    for group in group_members(configs):
        idx = [owned[j] for j in group]
        size = sweep.max_population or len(idx)
        calls.extend(idx[k:k + size] for k in range(0, len(idx), size))
    return calls


def run_sweep(path: str | Path, out: str | Path | None = None, *, progress: bool = True) -> Path:
    """Runs (or resumes) the sweep in ``path``; returns the results folder.

    Args:
        path: the sweep YAML file.
        out: the results folder (default ``sweeps/<name>``); created if missing. If it holds
            a different sweep's plan, nothing runs (``ConfigError``).
        progress: a progress bar over the whole sweep (members) on stderr.

    Returns:
        The results folder (``results.csv`` is written by process 0 once all members exist).
    """
    import jax
    from tqdm.auto import tqdm

    from zospi_jax.run.population import PopulationMemoryError, estimate_memory, owned_by_this_process, train_group

    sweep = load_sweep(path)
    out = Path(out) if out is not None else Path("sweeps") / sweep.name
    (out / "members").mkdir(parents=True, exist_ok=True)
    (out / "configs").mkdir(exist_ok=True)
    plan = _plan(sweep)
    plan_path = out / "plan.json"
    if plan_path.exists() and json.loads(plan_path.read_text()) != json.loads(json.dumps(plan)):
        raise ConfigError(f"results folder {str(out)!r} holds a different sweep; choose another folder")
    if jax.process_index() == 0:
        files.write_text(plan_path, json.dumps(plan, indent=1))
        files.write_text(out / "sweep.yaml", Path(path).read_text())
        for m in sweep.members:
            files.write_text(out / "configs" / f"{m.id}.json", json.dumps(m.config.to_dict(), indent=1))

    owned = owned_by_this_process(len(sweep.members))
    done = {i for i in owned if (out / "members" / f"{sweep.members[i].id}.csv").exists()}
    calls = [c for c in ([i for i in call if i not in done] for call in plan_calls(sweep, owned)) if c]
    for call in calls:  # every call checked before the first compiles
        estimate = estimate_memory(sweep.members[call[0]].config, len(call))
        if not estimate.fits:
            raise PopulationMemoryError(
                f"sweep {sweep.name}: the call of {len(call)} member(s) from {sweep.members[call[0]].id} does not fit: "
                f"{estimate.describe()}. Set max_population in the sweep file, or lower buffer_size.")
    bar = tqdm(total=len(owned), initial=len(done), unit="member", disable=not progress, file=sys.stderr,
               desc=f"sweep {sweep.name}", dynamic_ncols=True)
    try:
        for call in calls:
            start = time.perf_counter()
            result = train_group([sweep.members[i].config for i in call], indices=call, check_memory=False)
            seconds = time.perf_counter() - start
            for j, i in enumerate(call):
                files.write_text(out / "members" / f"{sweep.members[i].id}.csv", _member_csv({k: v[j] for k, v in result.metrics.items()}))
            with (out / "calls.jsonl").open("a") as f:
                f.write(json.dumps({"members": [sweep.members[i].id for i in call], "seconds": round(seconds, 2),
                                    "process": jax.process_index(), "devices": len(jax.local_devices())}) + "\n")
            bar.update(len(call))
    finally:
        bar.close()
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("zospi sweep: every member written")
    if jax.process_index() == 0:
        write_results(sweep, out)
    return out


@dataclass(frozen=True)
class SweepArgs:
    """``zospi sweep``'s arguments."""

    file: tyro.conf.Positional[Annotated[Path, tyro.conf.arg(metavar="FILE")]]
    """The sweep YAML file."""
    out: Path | None = None
    """Results folder (default: sweeps/<name>); rerun to resume."""
    progress: bool = True
    """A progress bar over the sweep's members on stderr (--no-progress: none)."""
    coordinator: str | None = None
    """HOST:PORT of process 0, for jax.distributed.initialize (multi-host)."""
    num_processes: int | None = None
    """With --coordinator: how many processes in all."""
    process_id: int | None = None
    """With --coordinator: this process's rank, 0..N-1."""


def _check_args(args: SweepArgs) -> None:
    """Raises ``ConfigError`` naming the multi-host flag that is missing or out of range."""
    multi = (args.num_processes, args.process_id)
    if args.coordinator is None:
        if multi != (None, None):
            raise ConfigError("--num-processes and --process-id go with --coordinator HOST:PORT")
        return
    if None in multi:
        raise ConfigError("--coordinator needs --num-processes and --process-id")
    if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
        raise ConfigError(f"--process-id must be in 0..{args.num_processes - 1} and --num-processes >= 1; got "
                          f"--process-id {args.process_id} --num-processes {args.num_processes}")


def main(argv: list[str] | SweepArgs | None = None) -> int:
    """``zospi sweep FILE [--out DIR] [--no-progress] [multi-host options]``: the arguments, or
    the ``SweepArgs`` ``zospi sweep`` parsed (its parse errors one line, ``zospi_jax.cli``)."""
    args = argv if isinstance(argv, SweepArgs) else tyro.cli(SweepArgs, args=argv, prog="zospi sweep",
                                                             description=__doc__)
    try:
        _check_args(args)
        load_sweep(args.file)
    except ConfigError as err:
        print(f"zospi: error: {err}", file=sys.stderr)
        return 2
    if args.coordinator:
        import jax

        jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=args.num_processes,
                                   process_id=args.process_id)
    from zospi_jax.run.population import PopulationMemoryError

    try:
        out = run_sweep(args.file, args.out, progress=args.progress)
    except (ConfigError, PopulationMemoryError) as err:
        print(f"zospi: error: {err}", file=sys.stderr)
        return 2
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
