"""The installed package: a wheel built from this checkout holds every subpackage, installs the
envs as zospi_jax.envs and no top-level `envs` (the repository's envs/ is a link to
zospi_jax/envs), and works from where it was installed."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_installs_envs_as_zospi_jax_envs_and_no_top_level_envs(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)], check=True,
                   capture_output=True)
    (wheel,) = dist.glob("zospi_jax-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"zospi_jax/envs/__init__.py", "zospi_jax/envs/maze.py", "zospi_jax/envs/maze_drawing.py",
            "zospi_jax/algos/sac.py", "zospi_jax/trainer.py", "zospi_jax/run/driver.py",
            "zospi_jax/storage/policy.py", "zospi_jax/analysis/render.py", "zospi_jax/presets/maze.yaml"} <= names
    assert not [n for n in names if n.split("/")[0] in ("envs", "experiments", "tests")]
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                   check=True, capture_output=True)
    assert not (site / "envs").exists() and (site / "zospi_jax" / "envs" / "maze.py").is_file()
    code = ("import zospi_jax, zospi_jax.envs as e; print(zospi_jax.__file__); print(e.__file__); "
            "print(e.make_env('four_solution_maze').env.observation_size)")
    env = {**os.environ, "PYTHONPATH": str(site), "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[0] == str(site / "zospi_jax" / "__init__.py")
    assert out[1] == str(site / "zospi_jax" / "envs" / "__init__.py")
    assert out[2:] == ["2"]  # the maze's 2-D observation, from the installed copy


def test_a_checkout_on_the_path_finds_zospi_jax_envs_in_envs(tmp_path):
    """As on a machine that runs the checkout without installing it (PYTHONPATH at the repository)."""
    code = "import zospi_jax.envs as e, zospi_jax.envs.maze as m; print(e.__file__); print(m.__name__)"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == [str(ROOT / "zospi_jax" / "envs" / "__init__.py"), "zospi_jax.envs.maze"]
    assert (ROOT / "envs").resolve() == (ROOT / "zospi_jax" / "envs").resolve()  # the top-level folder


def test_every_test_the_quick_tier_leaves_out_still_exists():
    from conftest import slow_test_names

    root = Path(__file__).resolve().parents[1]
    missing = [name for name in sorted(slow_test_names())
               if f"def {name.split('::')[1]}(" not in (root / name.split("::")[0]).read_text()]
    assert not missing, f"tests/slow_tests.txt names tests that no longer exist: {missing}"
