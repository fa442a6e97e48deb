"""Pieces the experiment scripts share: the one-line error exit, argument checks, the timing
helpers of the benchmarks, the records they write and the markdown tables they print."""

from __future__ import annotations

import contextlib
import dataclasses
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from zospi_jax.storage import files
from zospi_jax.storage.provenance import provenance


class ScriptError(ValueError):
    """A script's argument or input is invalid; the message names it."""


@contextlib.contextmanager
def exit_on_script_error(prog: str) -> Iterator[None]:
    """Turns a ``ScriptError`` raised inside into one ``PROG: error: ...`` line and exit status 2."""
    try:
        yield
    except ScriptError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def require_positive(args: Any, *fields: str) -> None:
    """Raises ``ScriptError`` naming the flag when a field of ``args`` (an int, or every int of a
    tuple) is not positive, or a tuple field is empty."""
    for name in fields:
        value = getattr(args, name)
        values = value if isinstance(value, tuple) else (value,)
        flag = "--" + name.replace("_", "-")
        if not values:
            raise ScriptError(f"{flag} needs at least one value")
        bad = [v for v in values if v <= 0]
        if bad:
            raise ScriptError(f"{flag} must be positive, got {bad[0]}")


def timed(fn: Callable, *args: Any) -> tuple[float, Any]:
    """Seconds of one call of ``fn(*args)`` up to ``block_until_ready``, and its output."""
    import jax

    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - start, out


def _as_dict(args: Any) -> dict[str, Any]:
    return dataclasses.asdict(args) if dataclasses.is_dataclass(args) else dict(vars(args))


def report_head(args: Any) -> dict[str, Any]:
    """The first keys of a benchmark's JSON report: ``versions`` (libraries and device),
    ``provenance`` (command, date, commit, versions, device) and the script's ``args``."""
    record = provenance()
    return {"versions": record["versions"], "provenance": record, "args": _as_dict(args)}


write_json = files.write_json
"""Writes JSON atomically (``zospi_jax.storage.files``): a call cut short never leaves half a file."""


def machine() -> dict[str, Any]:
    """This machine's CPU (cores and model, from /proc/cpuinfo where there is one) and memory."""
    import os

    model, memory = None, None
    with contextlib.suppress(OSError):
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), None)
    with contextlib.suppress(OSError, StopIteration, ValueError):
        memory = round(int(next(line.split()[1] for line in Path("/proc/meminfo").read_text().splitlines()
                                if line.startswith("MemTotal:"))) / 2**20, 1)
    return {"cpus": os.cpu_count(), "cpu_model": model, "memory_gib": memory}


def fresh_python(label: str, code: str, *args: str, **run_kwargs: Any) -> subprocess.CompletedProcess:
    """One fresh ``python -c code args...`` (``subprocess.run`` keywords such as ``env`` and ``cwd``
    pass through), its output captured; a failure stops the script, naming ``label``."""
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=False, **run_kwargs)
    if done.returncode != 0:
        raise SystemExit(f"{label} failed: {done.stderr[-2000:]}")
    return done


def write_record(path: Path, record: dict[str, Any]) -> dict[str, Any]:
    """A measurement's record with this machine (``machine``) and the provenance (command, commit,
    versions), written to ``path`` as JSON; returns what was written."""
    record = {**record, **machine(), "provenance": provenance()}
    write_json(path, record)
    return record


def write_versions(out: Path, args: Any, **extra: Any) -> Path:
    """``versions.json`` in ``out``: this process's provenance (command, date, commit, versions,
    device) and the script's arguments."""
    return write_json(Path(out) / "versions.json", {**provenance(), "args": _as_dict(args), **extra})


def run_missing_cells(out: Path, cells: Sequence[tuple[str, Callable[[], Any]]], seeds: int) -> None:
    """Runs each ``(name, run)`` of a study whose ``out/cells/<name>.json`` is missing and writes what
    ``run()`` returns there; finished cells are skipped, so a stopped study loses at most one cell."""
    for name, run in cells:
        path = Path(out) / "cells" / f"{name}.json"
        if path.exists():
            print(f"{name}: done already", flush=True)
            continue
        print(f"{name}: training {seeds} seeds", flush=True)
        write_json(path, run())


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table with one line per row."""
    lines = ["| " + " | ".join(map(str, header)) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def progress_bar(total: int, desc: str, enabled: bool = True):
    """One progress bar over a whole script run (env steps of every run it trains), on stderr:
    steps done, the last return, time left. Scripts advance it from the driver's ``on_chunk``."""
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, desc=desc, disable=not enabled, dynamic_ncols=True,
                file=sys.stderr, smoothing=0.3)
