"""Atomic file writes: the one place where the library and its scripts put a file in place.

Each writer writes beside the destination and renames into place (``os.replace``, atomic on one
file system), so a reader, or a run stopped halfway, sees the old file or the new one, never half
of one. Parents are created.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator


def write_text(path: str | Path, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with written(path) as tmp:
        tmp.write_text(text)
    return path


def write_json(path: str | Path, value: Any, indent: int = 2) -> Path:
    """Writes ``value`` as indented JSON atomically (values JSON lacks are written as text)."""
    return write_text(path, json.dumps(value, indent=indent, default=str))


@contextlib.contextmanager
def written(path: str | Path) -> Iterator[Path]:
    """A temporary file beside ``path`` to write in; renamed onto ``path`` when the block ends
    without an error, removed when it raises."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def written_dir(path: str | Path) -> Iterator[Path]:
    """A temporary folder beside ``path`` to fill; it replaces ``path`` (and whatever folder was
    there) when the block ends without an error, and is removed when it raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
