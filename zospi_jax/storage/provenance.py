"""What produced a result: library versions, device, commit, command and date.

Every run folder records ``versions()`` in its ``config.json``; the experiment scripts write
``provenance()`` as ``provenance.json`` beside their data, so that no one copies it by hand.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

LIBRARIES = ("jax", "jaxlib", "flax", "optax", "brax", "mujoco", "mujoco-mjx", "flashbax", "orbax-checkpoint")
"""The libraries whose versions decide results."""


def versions() -> dict[str, str]:
    """Python's and the ``LIBRARIES``' versions, and the first device's kind."""
    import jax

    out = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["device"] = str(jax.devices()[0].device_kind)
    return out


def tpu_versions() -> dict[str, str]:
    """The TPU compiler's package (libtpu) and jax, for results compiled for a TPU here."""
    out = {}
    for name in ("jax", "jaxlib", "libtpu"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_commit(root: Path | None = None) -> str | None:
    """The checkout's commit (with ``+dirty`` when files differ from it), or None outside git."""
    root = root or Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None


def provenance(argv: list[str] | None = None, **extra: Any) -> dict[str, Any]:
    """A record of this process: command, UTC date, commit, versions and device, plus ``extra``."""
    import jax

    device = jax.devices()[0]
    return {
        "command": " ".join([Path(sys.argv[0]).name if sys.argv else "python", *(sys.argv[1:] if argv is None else argv)]),
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "commit": git_commit(),
        "versions": versions(),
        "device": f"{device.platform} {device.device_kind}",
        "device_count": jax.device_count(),
        **extra,
    }


def write_provenance(folder: Path, argv: list[str] | None = None, **extra: Any) -> Path:
    """Writes ``provenance()`` to ``folder/provenance.json``; returns the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "provenance.json"
    path.write_text(json.dumps(provenance(argv, **extra), indent=2, default=str))
    return path
