"""Plug-ins: modules that register algorithms and envs, found by the ``zospi`` command too.

A plug-in is any module whose import registers something (``zospi_jax.algos.register_algorithm``,
``zospi_jax.envs.register_env``). Three ways bring one in:

* ``zospi ... --plugin my_algo.py`` (a file) or ``--plugin my_package.my_algo`` (a module name),
  on any command, as often as needed (``load``);
* an installed package that declares it under the entry-point group ``zospi_jax``
  (``[project.entry-points.zospi_jax] my_algo = "my_package.my_algo"`` in its pyproject.toml):
  every ``zospi`` command imports those first (``load_entry_points``);
* an import in the user's own Python code, before ``train``.

Each registration remembers the plug-in it came from (``origin``): the run folder's config.json
lists the plug-ins of its algorithm and env (``for_config``), so that ``zospi eval``, ``render``,
``compare`` and ``--resume`` import them again (``load_recorded``), and a plug-in that cannot be
imported any more is one error naming it. This module imports nothing heavy: ``zospi --help``
stays fast.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import json
import sys
from importlib import metadata
from pathlib import Path
from typing import Iterator

ENTRY_POINT_GROUP = "zospi_jax"
"""The entry-point group an installed package declares its plug-in modules under."""

_ORIGINS: dict[tuple[str, str], str] = {}
"""(kind, name) -> the plug-in that registered it (``"algo"`` or ``"env"``)."""
_LOADING: list[str] = []
"""The plug-in being imported now (innermost last)."""
_LOADED: dict[str, str] = {}
"""Every plug-in imported, by its recorded form, to the module name it was imported as."""


class PluginError(ImportError):
    """A plug-in module cannot be found or fails on import; the message names it."""


def recorded_form(spec: str) -> str:
    """How a plug-in is written down: a file as its absolute path, a module by its name."""
    path = Path(spec)
    if spec.endswith(".py") or path.is_file():
        return str(path.resolve())
    return spec


@contextlib.contextmanager
def _registering_as(form: str) -> Iterator[None]:
    _LOADING.append(form)
    try:
        yield
    finally:
        _LOADING.pop()


def load(spec: str) -> str:
    """Imports the plug-in ``spec`` (a ``.py`` file or a module name) once; what it registers is
    then known to ``Config``, the CLI and populations. Returns its recorded form. Raises
    ``PluginError`` naming it when it cannot be found or fails on import."""
    form = recorded_form(spec)
    if form in _LOADED:
        return form
    with _registering_as(form):
        if form.endswith(".py") or Path(form).is_absolute():
            path = Path(form)
            if not path.is_file():
                raise PluginError(f"plug-in {spec!r}: no such file ({form})")
            name = f"zospi_plugin_{path.stem}_{abs(hash(form)) % 10**8}"
            module_spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(module_spec)
            sys.modules[name] = module  # dataclasses and pickling look their module up by name
            try:
                module_spec.loader.exec_module(module)
            except Exception as err:
                del sys.modules[name]
                raise PluginError(f"plug-in {spec!r} failed on import: {type(err).__name__}: {err}") from err
        else:
            name = form
            try:
                importlib.import_module(form)
            except ModuleNotFoundError as err:
                if err.name and form.startswith(err.name):
                    raise PluginError(f"plug-in module {form!r} cannot be imported (no module named "
                                      f"{err.name!r}; is it installed, or on PYTHONPATH?)") from None
                raise PluginError(f"plug-in {form!r} failed on import: {type(err).__name__}: {err}") from err
            except Exception as err:
                raise PluginError(f"plug-in {form!r} failed on import: {type(err).__name__}: {err}") from err
    _LOADED[form] = name
    return form


def load_entry_points() -> list[str]:
    """Imports every module that an installed package declares under ``ENTRY_POINT_GROUP``;
    returns their recorded forms (module names)."""
    forms = []
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        module = entry.value.partition(":")[0].strip()
        forms.append(load(module))
    return forms


def note_registration(kind: str, name: str) -> None:
    """Called by the registries: ``name`` of ``kind`` comes from the plug-in being imported, if
    any (a registration from the user's own code or the package records none)."""
    if _LOADING:
        _ORIGINS[(kind, name)] = _LOADING[-1]
    else:
        _ORIGINS.pop((kind, name), None)


def origin(kind: str, name: str) -> str | None:
    """The plug-in that registered ``name`` (``kind`` "algo" or "env"), or None."""
    return _ORIGINS.get((kind, name))


def for_config(config) -> list[str]:
    """The plug-ins a run of ``config`` needs again: those of its algorithm and its env."""
    found = [origin("algo", config.algo), origin("env", config.env)]
    return list(dict.fromkeys(p for p in found if p))


def recorded_in(path: str | Path) -> list[str]:
    """The plug-ins recorded by the run folder that holds ``path`` (a run folder, a saved policy
    folder inside one, or a sweep's results folder): its config.json's ``plugins``."""
    path = Path(path)
    for folder in [path, *path.parents][:4]:
        record = folder / "config.json"
        if record.is_file():
            try:
                return list(json.loads(record.read_text()).get("plugins") or [])
            except (OSError, ValueError, AttributeError):
                return []
    return []


def load_recorded(path: str | Path) -> list[str]:
    """Imports the plug-ins recorded for ``path`` (``recorded_in``); a plug-in that cannot be
    imported raises ``PluginError`` naming it and the run folder."""
    forms = recorded_in(path)
    for form in forms:
        try:
            load(form)
        except PluginError as err:
            raise PluginError(f"{str(path)!r} was trained with plug-in {form!r}, which cannot be loaded here: "
                              f"{err}") from None
    return forms
