"""Starting up: ``zospi --help`` imports neither jax nor the trainer, and once ``zospi_jax`` is
imported, brax and MuJoCo print nothing on standard output, whatever imports them next."""

import subprocess
import sys


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_help_imports_no_jax():
    proc = _run("import sys\nfrom zospi_jax.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
                "print(sorted(m for m in ('jax', 'brax', 'mujoco', 'flax') if m in sys.modules))")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]" and "commands:" in proc.stdout


def test_brax_after_zospi_jax_prints_nothing():
    proc = _run("import zospi_jax\nimport brax\nfrom brax import envs\nimport mujoco.mjx\n"
                "from zospi_jax import Config\nprint(Config().algo)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "zospi\n"


def test_listing_the_envs_imports_no_jax_or_brax_and_building_one_imports_its_module():
    # The built-ins register by import path with declared facts: `zospi envs` lists them unbuilt.
    proc = _run("import sys\nfrom zospi_jax.cli import main\nmain(['envs'])\n"
                "print(sorted(m for m in ('jax', 'brax', 'flax', 'mujoco.mjx', 'gymnax', 'zospi_jax.envs.maze') "
                "if m in sys.modules))\n"
                "from zospi_jax.envs import make_env\nmake_env('probe_two_peak')\n"
                "print('zospi_jax.envs.probes' in sys.modules, 'zospi_jax.envs.maze' in sys.modules)")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[-2:] == ["[]", "True False"] and "four_solution_maze" in proc.stdout


def test_an_env_registered_by_import_path_is_checked_by_its_targets_signature_and_imported_when_built(monkeypatch):
    import pytest

    from zospi_jax.envs import EnvError, check_env_kwargs, env_names, get_spec, make_env, register_env, registry

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # registered for this test only

    register_env("test_deferred_maze", "zospi_jax.envs.maze:FourSolutionMaze", episode_length=None, overwrite=True)
    with pytest.raises(EnvError, match="takes no setting 'sise'"):
        check_env_kwargs("test_deferred_maze", {"sise": 8})
    assert make_env("test_deferred_maze", env_kwargs={"size": 8}).episode_length == 16
    register_env("test_deferred_missing", "no_such_module_here:Env", episode_length=5, overwrite=True)
    with pytest.raises(EnvError, match="'no_such_module_here:Env' cannot be imported"):
        make_env("test_deferred_missing")
    with pytest.raises(EnvError, match="import path is 'module:QualName'"):
        register_env("test_deferred_bad", "no_colon", episode_length=5)
    assert "test_deferred_bad" not in env_names()
    assert get_spec("test_deferred_maze").source == "user"


def test_the_startup_benchmark_times_every_command_and_records_what_each_imported(tmp_path, capsys):
    import json

    from experiments import startup

    assert startup.main(["--repeats", "1", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "startup.json").read_text())
    assert set(record["results"]) == set(startup.COMMANDS) and record["provenance"]["command"]
    assert record["results"]["zospi envs"]["imports"] == [] and record["results"]["import jax"]["imports"] == ["jax"]
    assert all(len(r["seconds"]) == 1 and r["median"] > 0 for r in record["results"].values())
    assert "| zospi envs |" in capsys.readouterr().out
