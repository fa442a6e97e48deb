"""``zospi compare``: learning curves of several runs in one figure, and a table of returns.

Inputs are run folders of ``zospi train`` (``config.json`` + ``metrics.csv``) and sweep results
folders of ``zospi sweep`` (``plan.json``, ``configs/<id>.json``, ``members/<id>.csv``: each
member counts as one run). Runs whose configs differ only in ``seed`` form one setting: the
figure draws its mean evaluation return over seeds with the range between the lowest and the
highest seed shaded, and the table gives, per setting, the final and the best evaluation
return as mean +- std over seeds. ``metric`` draws any other column of ``metrics.csv`` instead
(an algorithm's diagnostics, a loss). A setting is named by the config fields that differ between
the settings (by its first folder's name where none or more than ``MAX_LABEL_FIELDS`` do).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zospi_jax.config import Config, ConfigError


MAX_LABEL_FIELDS = 3
"""Settings that differ in more fields than this are named by their first folder instead."""


class CompareError(ValueError):
    """An input is not a run or sweep folder, or holds no evaluations."""


@dataclass
class Run:
    name: str
    config: dict
    steps: np.ndarray
    returns: np.ndarray


@dataclass
class Setting:
    label: str
    runs: list[Run]

    @property
    def finals(self) -> np.ndarray:
        return np.array([r.returns[-1] for r in self.runs])

    @property
    def bests(self) -> np.ndarray:
        return np.array([np.nanmax(r.returns) if np.any(np.isfinite(r.returns)) else np.nan for r in self.runs])


def _curve(path: Path, metric: str = "eval_return") -> tuple[np.ndarray, np.ndarray]:
    try:
        with path.open() as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            columns = reader.fieldnames or []
    except (OSError, UnicodeDecodeError) as err:
        raise CompareError(f"{str(path)!r} cannot be read ({err})") from None
    if metric not in columns:
        listed = ", ".join(c for c in columns if c not in ("env_steps", "member"))
        raise CompareError(f"{str(path)!r} has no column {metric!r}; its columns: {listed}")
    try:
        steps = np.array([float(r["env_steps"]) for r in rows])
        values = np.array([float(r[metric]) for r in rows])
    except (KeyError, ValueError, TypeError) as err:
        raise CompareError(f"{str(path)!r} is not a metrics file with env_steps and {metric} ({err})") from None
    if not len(rows):
        raise CompareError(f"{str(path)!r} holds no evaluations yet")
    return steps, values


def _config(values, where: Path) -> dict:
    try:
        return Config.from_dict(values, drop_foreign=True).to_dict()
    except (ConfigError, TypeError) as err:
        raise CompareError(f"{str(where)!r} holds no valid config ({err})") from None


def read_runs(path: str | Path, metric: str = "eval_return") -> list[Run]:
    """The runs in a run folder (one) or a sweep results folder (its finished members), with the
    ``metric`` column as their curve."""
    path = Path(path)
    if not path.is_dir():
        raise CompareError(f"{str(path)!r} is not a folder")
    if (path / "config.json").is_file() and (path / "metrics.csv").is_file():
        try:
            values = json.loads((path / "config.json").read_text())["config"]
        except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as err:
            raise CompareError(f"{str(path / 'config.json')!r} is not a zospi run config ({err})") from None
        return [Run(path.name, _config(values, path / "config.json"), *_curve(path / "metrics.csv", metric))]
    if (path / "plan.json").is_file():
        runs = []
        for member in json.loads((path / "plan.json").read_text()):
            curve = path / "members" / f"{member['id']}.csv"
            if not curve.is_file():
                continue  # not trained yet
            config_file = path / "configs" / f"{member['id']}.json"
            try:
                values = json.loads(config_file.read_text())
            except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
                raise CompareError(f"{str(config_file)!r} cannot be read ({err})") from None
            runs.append(Run(f"{path.name}/{member['label']}", _config(values, config_file), *_curve(curve, metric)))
        if not runs:
            raise CompareError(f"sweep folder {str(path)!r} has no finished member yet")
        return runs
    raise CompareError(f"{str(path)!r} is neither a run folder (config.json, metrics.csv) nor a sweep results "
                       "folder (plan.json)")


def group(runs: list[Run]) -> list[Setting]:
    """Runs of the same config but for the seed, in order of first appearance, labelled by the
    fields in which the settings differ."""
    keyed: dict[str, list[Run]] = {}
    for run in runs:
        key = json.dumps({k: v for k, v in run.config.items() if k != "seed"}, sort_keys=True)
        keyed.setdefault(key, []).append(run)
    configs = [json.loads(k) for k in keyed]
    differ = [f for f in configs[0] if any(c.get(f) != configs[0].get(f) for c in configs)]
    settings = []
    for config, members in zip(configs, keyed.values()):
        if 0 < len(differ) <= MAX_LABEL_FIELDS:
            label = ", ".join(f"{f}={_plain(config.get(f))}" for f in differ)
        else:
            label = members[0].name + (f" (+{len(members) - 1} seeds)" if len(members) > 1 else "")
        settings.append(Setting(label, members))
    return settings


def _plain(value) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


def table(settings: list[Setting], metric: str = "eval_return") -> str:
    """The markdown table: per setting, seeds, final and best return (mean +- std over seeds), or
    of ``metric`` (final and highest; nan evaluations, such as a chunk without updates, skipped)."""
    name = "return" if metric == "eval_return" else metric
    lines = [f"| setting | seeds | steps | final {name} | best {name} |", "| --- | --- | --- | --- | --- |"]
    for s in settings:
        steps = max(int(r.steps[-1]) for r in s.runs)
        lines.append(f"| {s.label} | {len(s.runs)} | {steps} | {_mean_std(s.finals)} | {_mean_std(s.bests)} |")
    return "\n".join(lines) + "\n"


def _mean_std(values: np.ndarray) -> str:
    return f"{np.mean(values):.2f} +- {np.std(values):.2f}" if len(values) > 1 else f"{values[0]:.2f}"


def plot(settings: list[Setting], path: Path, title: str, metric: str = "eval_return") -> None:
    """Mean evaluation return per setting, shaded between its lowest and highest seed; runs cut
    short count where they have points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from zospi_jax.analysis import plotting

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for s in settings:
        length = min(len(r.returns) for r in s.runs)
        curves = np.stack([r.returns[:length] for r in s.runs])
        steps = s.runs[0].steps[:length]
        line, = ax.plot(steps, curves.mean(axis=0), label=f"{s.label} ({len(s.runs)} seed{'s' * (len(s.runs) > 1)})")
        if len(s.runs) > 1:
            ax.fill_between(steps, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.2)
    plotting.finish_curves(fig, ax, path, title, "evaluation return" if metric == "eval_return" else metric)


def compare(paths: list[str | Path], out: str | Path = "compare.png",
            metric: str = "eval_return") -> tuple[Path, Path, str]:
    """Writes the figure of ``metric`` (a metrics.csv column) to ``out`` and the table beside it
    (``out`` with suffix ``.md``).

    Returns:
        ``(figure, table file, table text)``.

    Raises:
        CompareError: no inputs, or an input that is not a run or sweep folder.
    """
    if not paths:
        raise CompareError("give at least one run or sweep folder")
    runs = [run for p in paths for run in read_runs(p, metric)]
    settings = group(runs)
    out = Path(out)
    if out.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise CompareError(f"--out {str(out)!r}: the figure must be a .png, .pdf or .svg file")
    out.parent.mkdir(parents=True, exist_ok=True)
    envs = sorted({r.config["env"] for r in runs})
    plot(settings, out, title=" / ".join(envs), metric=metric)
    text = table(settings, metric)
    table_file = out.with_suffix(".md")
    table_file.write_text(text)
    return out, table_file, text
