"""What the ``zospi`` commands print: their own output only, none of the messages brax and MuJoCo
print when imported or when they load a model (``zospi_jax/envs/quiet.py``); and for an env setting of the
wrong type, one error line before anything is announced, compiled or written."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parent.parent
KNOWN_NOISE = ("Failed to import warp", "Failed to import mujoco_warp", "not actively being maintained",
               "settotalmass", "NaN or Inf found")


def zospi(args, cwd):
    """Runs ``zospi ARGS`` in a fresh process in ``cwd``, importing this checkout."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", "zospi_jax.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def assert_quiet(proc):
    assert proc.returncode == 0, proc.stderr[-4000:]
    for stream, text in (("stdout", proc.stdout), ("stderr", proc.stderr)):
        noisy = [line for line in text.splitlines() if any(n in line for n in KNOWN_NOISE)]
        assert not noisy, f"{stream}: {noisy}"


def test_zospi_envs_and_train_help_print_no_third_party_messages(tmp_path):
    # --env halfcheetah builds it: brax's maintenance warning and MuJoCo's settotalmass one.
    proc = zospi(["envs", "--env", "halfcheetah"], tmp_path)
    assert_quiet(proc)
    assert proc.stdout.splitlines()[1].split()[:3] == ["halfcheetah", "17", "6"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo's log of its settotalmass warning
    import zospi_jax.envs as envs

    proc = zospi(["envs"], tmp_path)
    assert_quiet(proc)
    lines = proc.stdout.splitlines()
    assert lines[0].split()[:2] == ["name", "obs"] and [line.split()[0] for line in lines[1:]] == list(envs.env_names())
    proc = zospi(["train", "--help"], tmp_path)
    assert_quiet(proc)
    assert proc.stdout.startswith("usage: zospi train")


def test_a_short_training_run_prints_its_own_lines_only(tmp_path):
    """The first chunk is random warm-up: its diagnostics are NaN in metrics.csv and are left out of
    TensorBoard, which would otherwise warn about them on standard error."""
    proc = zospi(["train", "--total-steps", "64", "--eval-every", "32", "--start-steps", "32", "--num-envs", "4",
                  "--batch-size", "8", "--env-kwargs", "size=8", "--actor-hidden", "8", "--critic-hidden", "8",
                  "--n-local", "2", "--n-global", "2", "--eval-episodes", "2", "--no-progress", "--run-dir", "run"],
                 tmp_path)
    assert_quiet(proc)
    assert not [line for line in proc.stderr.splitlines() if "Warning" in line or "WARNING" in line], proc.stderr
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    header, first = rows[0].split(","), rows[1].split(",")
    assert first[header.index("zo_from_global")] == "nan" and len(rows) == 3


def test_an_env_setting_of_the_wrong_type_is_one_error_line_before_anything_is_announced_or_written(tmp_path):
    proc = zospi(["train", "--env", "gymnax/Pendulum-v1", "--env-kwargs", "max_torque=abc", "--run-dir", "run"],
                 tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "zospi: error: env 'gymnax/Pendulum-v1' setting max_torque takes a number (its default is 2.0), got 'abc'"]
    assert proc.stdout == "" and not (tmp_path / "run").exists() and not (tmp_path / "runs").exists()


def test_libtpu_installed_without_a_tpu_prints_none_of_its_start_up_warnings(tmp_path):
    """``pip install -e '.[tpu]'`` (for ``zospi bench --tpu``) on a machine with no TPU: jax's first
    backend start would load libtpu and print its ``could not determine TPU accelerator type``
    screen; importing zospi_jax first keeps jax on the CPU, quietly."""
    import importlib.util

    import pytest

    from zospi_jax import quiet_imports

    if importlib.util.find_spec("libtpu") is None:
        pytest.skip("libtpu is not installed here (pip install -e '.[tpu]'): nothing to hold back")
    if quiet_imports._present(quiet_imports.TPU_DEVICE_NODES + quiet_imports.GPU_DEVICE_NODES):
        pytest.skip("this machine has a TPU or GPU device node: jax starts that backend, as it should")
    env = {k: v for k, v in os.environ.items() if k != "JAX_PLATFORMS"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    code = "import zospi_jax, jax, os; print(jax.devices()[0].platform, os.environ['JAX_PLATFORMS'])"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["cpu", "cpu"]
    assert "TPU" not in proc.stderr, proc.stderr[-2000:]


def test_the_tpu_quieting_leaves_every_other_machine_alone(monkeypatch):
    """JAX_PLATFORMS is set only where libtpu is installed, jax not yet imported, the variable
    unset, and neither a TPU nor a GPU device node exists."""
    from zospi_jax import quiet_imports

    monkeypatch.delenv("JAX_PLATFORMS", raising=False)
    monkeypatch.delitem(sys.modules, "jax")
    monkeypatch.setattr(quiet_imports.importlib.util, "find_spec", lambda name: object())  # libtpu "installed"
    for tpu, gpu, expected in ((False, False, True), (True, False, False), (False, True, False)):
        nodes = quiet_imports.TPU_DEVICE_NODES * tpu + quiet_imports.GPU_DEVICE_NODES * gpu
        monkeypatch.setattr(quiet_imports, "_present", lambda patterns, nodes=nodes: bool(set(patterns) & set(nodes)))
        monkeypatch.delenv("JAX_PLATFORMS", raising=False)
        assert quiet_imports.skip_absent_tpu() is expected
        assert os.environ.get("JAX_PLATFORMS") == ("cpu" if expected else None)
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")  # the user's choice stands
    monkeypatch.setattr(quiet_imports, "_present", lambda patterns: False)
    assert quiet_imports.skip_absent_tpu() is False and os.environ["JAX_PLATFORMS"] == "cuda"
    monkeypatch.delenv("JAX_PLATFORMS")
    monkeypatch.setattr(quiet_imports.importlib.util, "find_spec", lambda name: None)  # no libtpu
    assert quiet_imports.skip_absent_tpu() is False and "JAX_PLATFORMS" not in os.environ


def test_a_plugin_that_imports_brax_first_prints_no_warp_lines(tmp_path):
    """A user's env file imports brax before anything of zospi_jax (the natural order); loaded
    by ``zospi ... --plugin``, it runs after the command has installed its import hook, so MuJoCo's
    Warp lines are held back whatever the file's own order. (A Python script of one's own that
    imports brax before zospi_jax has printed them already: import zospi_jax first.)"""
    (tmp_path / "my_env.py").write_text("import brax\nimport mujoco.mjx\nfrom brax import envs\n")
    proc = zospi(["algos", "--plugin", "my_env.py"], tmp_path)
    assert_quiet(proc)
    assert "zospi" in proc.stdout
