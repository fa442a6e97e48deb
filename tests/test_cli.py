"""``zospi train`` end to end: a run folder with every promised file."""

import csv
import json
import subprocess
import sys


def test_cli_train_writes_the_run_folder(tmp_path):
    args = ["train", "--total-steps", "800", "--eval-every", "400", "--start-steps", "400", "--env-kwargs", "size=8",
            "--batch-size", "32", "--n-local", "4", "--n-global", "4", "--actor-hidden", "16",
            "--critic-hidden", "16", "--eval-episodes", "4", "--updates-per-step", "1", "--no-progress"]
    proc = subprocess.run([sys.executable, "-m", "zospi_jax.cli", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("four_solution_maze-zospi-")
    for name in ("config.json", "metrics.csv", "learning_curve.png", "policy.png", "summary.json"):
        assert (run_dir / name).stat().st_size > 0, name
    assert any((run_dir / "policies").iterdir()) and list(run_dir.glob("events.out.tfevents.*"))
    rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
    assert [int(float(r["env_steps"])) for r in rows] == [400, 800]
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["config"]["total_steps"] == 800 and saved["versions"]["jax"]
    assert saved["config"]["env_kwargs"] == ["size=8"] and saved["env_class"] == "FourSolutionMaze"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert 0.0 <= summary["nearest_region_fraction"] <= 1.0
    assert "final eval return" in proc.stdout
