"""Plug-ins seen by the ``zospi`` command: ``--plugin FILE_OR_MODULE`` on any command, an installed
package's entry point (group ``zospi_jax``), and a run folder that remembers its plug-in so that
``eval``, ``compare`` and ``--resume`` find it again, each in a fresh process as a user runs it."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent

PLUGIN = textwrap.dedent('''
    """A user's algorithm: TD3 under a name of its own, with its actor on every update."""
    import dataclasses

    from zospi_jax.algos import get_algorithm, register_algorithm

    register_algorithm(dataclasses.replace(get_algorithm("td3"), name="{name}", summary="a plug-in's TD3"),
                       replace=True)
''')

TINY = ["--total-steps", "64", "--eval-every", "32", "--start-steps", "32", "--num-envs", "4", "--batch-size", "8",
        "--env-kwargs", "size=8", "--actor-hidden", "8", "--critic-hidden", "8", "--eval-episodes", "2",
        "--buffer-size", "128", "--no-progress", "--no-tensorboard"]


def zospi(args, cwd, pythonpath=()):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *map(str, pythonpath)])}
    return subprocess.run([sys.executable, "-m", "zospi_jax.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_a_plugin_file_trains_and_its_run_folder_finds_it_again_for_eval_compare_and_resume(tmp_path):
    (tmp_path / "my_algo.py").write_text(PLUGIN.format(name="my_td3"))
    listed = zospi(["algos", "--plugin", "my_algo.py"], tmp_path)
    assert listed.returncode == 0 and "my_td3" in listed.stdout, listed.stderr
    trained = zospi(["train", "--plugin", "./my_algo.py", "--algo", "my_td3", "--run-dir", "run", *TINY], tmp_path)
    assert trained.returncode == 0, trained.stderr[-3000:]
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert record["plugins"] == [str((tmp_path / "my_algo.py").resolve())] and record["config"]["algo"] == "my_td3"
    evaluated = zospi(["eval", "run", "--episodes", "2"], tmp_path)  # no --plugin: the run folder names it
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    assert json.loads((tmp_path / "run" / "eval.json").read_text())["episodes"] == 2
    compared = zospi(["compare", "run", "--out", "cmp.png"], tmp_path)
    assert compared.returncode == 0 and (tmp_path / "cmp.png").is_file(), compared.stderr[-3000:]
    resumed = zospi(["train", "--resume", "run", "--total-steps", "96", "--no-progress"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) == 96
    (tmp_path / "my_algo.py").rename(tmp_path / "moved.py")  # the plug-in is gone: one error naming it
    gone = zospi(["eval", "run"], tmp_path)
    assert gone.returncode == 2 and len(gone.stderr.strip().splitlines()) == 1, gone.stderr
    assert "was trained with plug-in" in gone.stderr and "my_algo.py" in gone.stderr


def test_a_plugin_that_cannot_be_imported_is_one_error_naming_it(tmp_path):
    missing = zospi(["algos", "--plugin", "no_such_module_here"], tmp_path)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "plug-in module 'no_such_module_here' cannot be imported" in missing.stderr
    (tmp_path / "broken.py").write_text("raise RuntimeError('half written')\n")
    broken = zospi(["algos", "--plugin", "broken.py"], tmp_path)
    assert broken.returncode == 2 and "failed on import: RuntimeError: half written" in broken.stderr


def test_an_installed_packages_entry_point_plugin_is_found_by_every_command(tmp_path):
    """A tiny package on the path with its dist-info, as ``pip install`` leaves it: the
    ``zospi_jax`` entry-point group names its module, and ``zospi`` imports it first."""
    site = tmp_path / "site"
    (site / "tiny_plugin").mkdir(parents=True)
    (site / "tiny_plugin" / "__init__.py").write_text(PLUGIN.format(name="tiny_td3"))
    info = site / "tiny_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tiny-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[zospi_jax]\ntiny = tiny_plugin\n")
    listed = zospi(["algos"], tmp_path, pythonpath=[site])
    assert listed.returncode == 0 and "tiny_td3" in listed.stdout, listed.stderr
    trained = zospi(["train", "--algo", "tiny_td3", "--run-dir", "run", *TINY], tmp_path, pythonpath=[site])
    assert trained.returncode == 0, trained.stderr[-3000:]
    assert json.loads((tmp_path / "run" / "config.json").read_text())["plugins"] == ["tiny_plugin"]
    assert zospi(["eval", "run", "--episodes", "2"], tmp_path, pythonpath=[site]).returncode == 0


def test_registrations_remember_their_plugin_and_user_code_records_none(tmp_path):
    import dataclasses

    from zospi_jax import Config, plugins
    from zospi_jax.algos import get_algorithm, register_algorithm

    (tmp_path / "p.py").write_text(PLUGIN.format(name="origin_td3"))
    form = plugins.load(str(tmp_path / "p.py"))
    assert plugins.origin("algo", "origin_td3") == form == str((tmp_path / "p.py").resolve())
    assert plugins.for_config(Config(algo="origin_td3")) == [form] and plugins.for_config(Config()) == []
    register_algorithm(dataclasses.replace(get_algorithm("td3"), name="origin_td3"), replace=True)  # from here
    assert plugins.origin("algo", "origin_td3") is None
    with pytest.raises(plugins.PluginError, match="no such file"):
        plugins.load(str(tmp_path / "nope.py"))
