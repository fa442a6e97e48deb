"""Pieces the experiment scripts share: the one-line error exit, the records they write and the
markdown tables they print."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Any, Iterator, Sequence

from zospi_jax.provenance import provenance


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


def write_versions(out: Path, args: Any, **extra: Any) -> Path:
    """``versions.json`` in ``out``: this process's provenance (command, date, commit, versions,
    device) and the script's arguments."""
    import dataclasses

    values = dataclasses.asdict(args) if dataclasses.is_dataclass(args) else dict(vars(args))
    path = Path(out) / "versions.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**provenance(), "args": values, **extra}, indent=2, default=str))
    return path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table with one line per row."""
    lines = ["| " + " | ".join(map(str, header)) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return "\n".join(lines) + "\n"
