"""Presets: the shipped YAML files, Config.from_preset, `zospi train --preset` and `zospi presets`."""

import subprocess
import sys
from pathlib import Path

import pytest

from zospi_jax import Config
from zospi_jax.cli import main
from zospi_jax.config import ConfigError
from zospi_jax.presets import load_preset, preset_names


def test_shipped_presets_load_and_maze_is_the_defaults():
    assert {"maze", "locomotion", "authors", "refine"} <= set(preset_names())
    for name in preset_names():
        preset = load_preset(name)
        assert preset.description and "\n" not in preset.description
        Config.from_preset(name)  # every preset is a valid config
    assert Config.from_preset("maze") == Config()


def test_authors_preset_holds_the_authors_values():
    c = Config.from_preset("authors")
    assert (c.algo_settings.zo_critic, c.algo_settings.zo_center, c.algo_settings.zo_mask, c.algo_settings.zo_score) == ("target", "target", True, "first")
    assert (c.algo_settings.local_dist, c.algo_settings.local_std, c.algo_settings.n_local, c.algo_settings.n_global) == ("uniform", 0.25, 50, 50)
    assert (c.algo_settings.global_range, c.algo_settings.global_range_per_action_dim, c.algo_settings.clip_candidates) == (0.5, True, False)
    assert c.algo_settings.global_half_width(6) == 3.0  # (U - 0.5) * action_dim * max_action
    assert (c.eps_uniform, c.start_steps, c.batch_size, c.updates_per_step, c.num_envs) == (0.1, 25_000, 25, 10, 1)
    assert c.actor_hidden == c.critic_hidden == (256, 256) and c.actor_lr == c.critic_lr == 3e-4


def test_from_preset_overrides_and_unknown_name():
    c = Config.from_preset("authors", env="probe_two_peak", batch_size=8, actor_hidden=[8])
    assert (c.env, c.batch_size, c.actor_hidden, c.algo_settings.zo_mask) == ("probe_two_peak", 8, (8,), True)
    with pytest.raises(ConfigError, match=r"^unknown preset 'nope'; available presets: authors, locomotion, maze"):
        Config.from_preset("nope")
    with pytest.raises(ConfigError, match="unknown config key"):
        Config.from_preset("maze", not_a_field=1)


def test_locomotion_script_reads_its_settings_from_the_preset():
    from types import SimpleNamespace

    from experiments.locomotion import config_for

    # The values experiments/locomotion.py held before the preset existed: every algorithm gets
    # the shared ones, ZOSPI also its zeroth-order values and eps_uniform.
    shared = dict(num_envs=40, updates_per_step=40, batch_size=256, actor_hidden=(256, 256),
                  critic_hidden=(256, 256), actor_lr=3e-4, critic_lr=3e-4, start_steps=10_000,
                  buffer_size=1_000_000, eval_episodes=16, backend="mjx")
    args = SimpleNamespace(steps=300_000, eval_every=0, smoke=False, num_envs=0, updates_per_step=0, preset=None)
    run = dict(env="hopper", total_steps=300_000, eval_every=30_000)
    assert config_for("hopper", "zospi", args) == Config.from_dict(dict(algo="zospi", **run, **shared, eps_uniform=0.1, algo_kwargs=dict(n_local=50, n_global=50, local_dist="uniform", local_std=0.25)))
    for algo in ("td3", "sac", "ddpg"):  # no zospi settings, no uniform exploration
        assert config_for("hopper", algo, args) == Config.from_dict(dict(algo=algo, **run, **shared))
    # The authors preset: TD3 gets its shared values (batch 25, 10 updates per interaction, 25k
    # random steps) and none of its ZOSPI settings or its perturbation network.
    authors = config_for("hopper", "td3", SimpleNamespace(**{**vars(args), "preset": "authors"}))
    assert (authors.batch_size, authors.start_steps, authors.eps_uniform, authors.algo_kwargs) == (25, 25_000, 0.0, ())


def _cli_config(monkeypatch, args):
    """The config `zospi train ARGS` would train, without training."""
    import zospi_jax.run.runner

    seen = {}

    def fake_train(config, **kwargs):
        seen["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr(zospi_jax.run.runner, "train", fake_train)
    with pytest.raises(SystemExit):
        main(["train", *args])
    return seen["config"]


def test_train_preset_then_config_file_then_flags(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.yaml").write_text("batch_size: 7\nlocal_std: 0.4\n")
    c = _cli_config(monkeypatch, ["--preset", "authors", "--no-progress", "--run-dir", "r1"])
    assert (c.batch_size, c.algo_settings.local_std, c.algo_settings.zo_mask) == (25, 0.25, True)
    c = _cli_config(monkeypatch, ["--preset", "authors", "--config-file", "c.yaml", "--no-progress",
                                  "--run-dir", "r2"])
    assert (c.batch_size, c.algo_settings.local_std, c.algo_settings.zo_mask) == (7, 0.4, True)  # the file beats the preset
    c = _cli_config(monkeypatch, ["--preset", "authors", "--config-file", "c.yaml", "--batch-size", "9",
                                  "--no-zo-mask", "--no-progress", "--run-dir", "r3"])
    assert (c.batch_size, c.algo_settings.local_std, c.algo_settings.zo_mask) == (9, 0.4, False)  # flags beat both


def test_cli_presets_lists_names_and_an_unknown_preset_is_one_error_line(tmp_path, capsys):
    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(preset_names())
    assert all(len(line.split(None, 1)) == 2 for line in lines)
    proc = subprocess.run([sys.executable, "-m", "zospi_jax.cli", "train", "--preset", "nope", "--run-dir",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"zospi: error: unknown preset 'nope'; available presets: {', '.join(preset_names())}"]
    assert not (tmp_path / "run").exists()


def test_presets_ship_as_package_data():
    text = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert '"zospi_jax.presets" = ["*.yaml"]' in text and '"zospi_jax.presets"' in text.split("packages = ")[1]
