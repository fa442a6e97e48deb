"""Named settings: YAML files of Config values shipped inside the package.

A preset file holds ``description`` (one line, listed by ``zospi presets``) and ``config`` (a
mapping of Config fields and algorithm settings by name; the settings an algorithm does not
declare are dropped when it runs the preset). ``Config.from_preset(NAME, **overrides)`` and ``zospi train --preset
NAME`` apply one, checked as any config is; a config file and flags override it;
``zospi_jax.config.preset_values(NAME)`` gives its checked values. This module only reads the
files: the checking lives with ``Config``, which imports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any



class PresetError(ValueError):
    """An unknown preset name, or a preset file that is not a description and a config."""


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    values: dict[str, Any]
    """Config fields as the file gives them (``Config.from_preset`` checks them)."""


def preset_names() -> tuple[str, ...]:
    """The shipped presets, sorted."""
    return tuple(sorted(p.name[:-5] for p in resources.files(__package__).iterdir() if p.name.endswith(".yaml")))


def load_preset(name: str) -> Preset:
    """Reads preset ``name``; an unknown name raises ``PresetError`` naming the available ones."""
    import yaml

    if name not in preset_names():
        raise PresetError(f"unknown preset {name!r}; available presets: {', '.join(preset_names())}")
    data = yaml.safe_load(resources.files(__package__).joinpath(f"{name}.yaml").read_text())
    if not isinstance(data, dict) or set(data) != {"description", "config"}:
        raise PresetError(f"preset {name!r} must be a mapping with exactly the keys description and config")
    return Preset(name, str(data["description"]), dict(data["config"] or {}))
