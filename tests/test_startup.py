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
