"""Bad input stops with a clear message before anything compiles; the CLI exits 2."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from zospi_jax import Config, ConfigError
from zospi_jax.config import HyperParams

BAD_CONFIGS = [
    (dict(algo="sax"), "algo must be one of"),
    (dict(total_steps=0), "total_steps must be a positive"),
    (dict(num_envs=-1), "num_envs must be a positive"),
    (dict(batch_size=0), "batch_size must be a positive"),
    (dict(n_local=0, n_global=0), "zero candidates"),
    (dict(n_local=-3), "n_local must be >= 0"),
    (dict(eps_uniform=1.5), "eps_uniform is a probability"),
    (dict(eps_uniform=-0.1), "eps_uniform is a probability"),
    (dict(gamma=1.0), "gamma must be in [0, 1)"),
    (dict(tau=0.0), "tau must be in (0, 1]"),
    (dict(actor_lr=-1e-3), "actor_lr must be a positive"),
    (dict(local_std=float("nan")), "local_std must be a positive"),
    (dict(batch_size=512, total_steps=256), "batch_size (512) must not exceed the replay capacity"),
    (dict(batch_size=512, buffer_size=100), "must not exceed the replay capacity"),
    (dict(eval_every=4, num_envs=8), "eval_every (4) must be >= num_envs"),
    (dict(actor_hidden=()), "actor_hidden and critic_hidden"),
    (dict(critic_hidden=(64, 0)), "actor_hidden and critic_hidden"),
    (dict(local_dist="cauchy"), "local_dist must be one of"),
    (dict(zo_score="max"), "zo_score must be one of"),
    (dict(score_dtype="float16"), "setting score_dtype must be one of"),
    (dict(backend="physx"), "backend must be one of"),
    (dict(total_steps=1.5), "total_steps must be an integer"),
    (dict(seed="zero"), "seed must be an integer"),
    (dict(env_kwargs=("size",)), "env_kwargs entries must read key=value"),
    (dict(env_kwargs=("size=2", "size=3")), "env_kwargs gives a key twice"),
    (dict(env=""), "env must be a registered name"),
    (dict(expl_noise=-0.1), "expl_noise must be a finite number >= 0"),
    (dict(checkpoint_every=-1), "checkpoint_every must be >= 0"),
    (dict(keep_checkpoints=0), "keep_checkpoints must be a positive integer"),
]


@pytest.mark.parametrize("values,message", BAD_CONFIGS)
def test_bad_config_raises_named_error(values, message):
    with pytest.raises(ConfigError, match=None) as err:
        Config.from_dict(values)
    assert message in str(err.value)


def test_unknown_keys_and_wrong_types_in_a_file(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("total_steps: 1000\nlearning_rate: 0.1\n")
    with pytest.raises(ConfigError, match="unknown config key.*'learning_rate'.*allowed keys"):
        Config.from_file(path)
    path.write_text("actor_hidden: [64, big]\n")
    with pytest.raises(ConfigError, match="actor_hidden must be a list of integers"):
        Config.from_file(path)
    path.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        Config.from_file(path)
    path.write_text("total_steps: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML/JSON"):
        Config.from_file(path)
    with pytest.raises(ConfigError, match="does not exist"):
        Config.from_file(tmp_path / "missing.yaml")


def test_file_round_trip_and_hyperparams_are_traced_floats(tmp_path):
    config = Config(algo="td3", actor_hidden=(32, 16), total_steps=4000)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(config.to_dict()))
    assert Config.from_file(path) == config
    hp = config.hyperparams()
    assert set(HyperParams.field_names()) >= {"actor_lr", "critic_lr", "gamma", "tau"}
    assert all(getattr(hp, n).dtype.name == "float32" for n in HyperParams.field_names())
    assert set(hp.algo) == {"target_noise", "target_noise_clip"}  # td3's traced settings: its target smoothing
    ucb = Config(algo="zospi_ucb", algo_kwargs=dict(local_std=0.2, phi=2.0)).hyperparams()
    assert set(ucb.algo) == {"local_std", "mask_prob", "phi"}
    assert float(ucb.algo["phi"]) == 2.0 and ucb.algo["local_std"].dtype.name == "float32"


def _tree_hash(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


CLI_BAD = [
    (["train", "--total-steps", "abc"], None),  # a parser error
    (["frobnicate"], "unknown command"),
    (["train", "--config-file", "bad.yaml"], "not valid YAML/JSON"),  # a file
    (["train", "--env-kwargs", "size=1", "--run-dir", "new"], "maze size must be an integer >= 2"),  # an env's own check
]
"""One of each kind, as real processes (each starts jax: 2-3 s); tests/test_bad_inputs.py runs every
case in this process."""


@pytest.mark.parametrize("args,message", CLI_BAD)
def test_cli_bad_input_exits_2_without_traceback_or_changes(tmp_path, args, message):
    (tmp_path / "bad.yaml").write_text("total_steps: [unclosed\n")
    (tmp_path / "unknown.yaml").write_text("nonsense: 1\n")
    (tmp_path / "bad.json").write_text('{"seed": 1,}')
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "metrics.csv").write_text("env_steps,eval_return\n1,2\n")
    before = _tree_hash(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "zospi_jax.cli", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    if message:
        assert message in proc.stderr
    assert _tree_hash(tmp_path) == before
    assert not (tmp_path / "runs").exists()


def _stored_configs(node):
    """Every mapping under a "config" key or in a "members" list of a JSON document."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "config" and isinstance(value, dict) and {"env", "algo", "total_steps"} <= set(value):
                yield value
            elif key == "members" and isinstance(value, list):
                yield from (v for v in value if isinstance(v, dict) and "algo" in v)
            else:
                yield from _stored_configs(value)
    elif isinstance(node, list):
        for value in node:
            yield from _stored_configs(value)


def test_every_config_the_repository_stores_still_loads():
    # Run folders and result files written by earlier versions (the algorithms' settings as
    # flat fields, retired fields, the maze's settings as fields) read as today's configs.
    root = Path(__file__).resolve().parents[1] / "docs" / "data"
    loaded, flat = 0, 0
    for path in sorted(root.rglob("*.json")):
        for values in _stored_configs(json.loads(path.read_text())):
            config = Config.from_dict(values, drop_foreign=True)  # as run folders are read
            loaded += 1
            flat += "n_global" in values
            assert config.algo == values["algo"] and config.total_steps == values["total_steps"], path
            if "n_global" in values and config.algo_settings is not None and hasattr(config.algo_settings, "n_global"):
                assert config.algo_settings.n_global == values["n_global"], path
    assert loaded >= 50 and flat >= 50, (loaded, flat)


def test_a_configs_settings_are_read_and_checked_once_and_equal_a_fresh_read(monkeypatch):
    from zospi_jax.algos.registry import Algorithm
    from zospi_jax.config import settings_mapping

    reads = []
    original = Algorithm.read_settings
    monkeypatch.setattr(Algorithm, "read_settings", lambda self, values: reads.append(values) or original(self, values))
    config = Config(algo="td3", algo_kwargs={"actor_every": 1, "target_noise": 0.3})
    settings = config.algo_settings
    assert len(reads) == 1 and config.algo_settings is settings and settings.actor_every == 1
    assert settings == original(config.algorithm, settings_mapping(config.algo_kwargs))
    assert config.replace(seed=3).algo_settings == settings and len(reads) == 2
