"""Checkpoints, exact resume, kills, the non-finite guard and bad resume input (docs/checkpoints.md).

One uninterrupted run (``reference``, in this process) is the yardstick: a run stopped and
resumed in other processes, a run SIGKILLed at several points and resumed, and the same run in
another process all end in a state equal to it leaf by leaf, bitwise (CPU), with the same
metrics rows.
"""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_config import _tree_hash

from zospi_jax import Config, ConfigError, cli, train
from zospi_jax.core import guards
from zospi_jax.storage import checkpointing
from zospi_jax.trainer import make_trainer

# 4 chunks of 160 steps; a periodic checkpoint after every chunk; buffer_size fixed so that
# total_steps is safe to change on resume.
TINY = dict(total_steps=640, eval_every=160, start_steps=160, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32,
            buffer_size=1280, n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,),
            updates_per_step=1, num_envs=4, checkpoint_every=160)


def _flags(**values) -> list[str]:
    out = []
    for name, value in values.items():
        out.append("--" + name.replace("_", "-"))
        if isinstance(value, dict):  # env_kwargs: key=value words
            out.extend(f"{k}={v}" for k, v in value.items())
        else:
            out.extend(str(v) for v in value) if isinstance(value, tuple) else out.append(str(value))
    return out


def _cli(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "zospi_jax.cli", "train", *args, "--no-progress"], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def _final(run_dir: Path):
    """The newest checkpoint of ``run_dir`` (state of numpy arrays, meta)."""
    config = checkpointing.run_config(run_dir)
    trainer = make_trainer(config)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(config.seed), config.hyperparams())
    return checkpointing.load(run_dir, abstract)


def _rows(run_dir: Path) -> list[dict]:
    """metrics.csv without the wall time (the one column that may differ)."""
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader((run_dir / "metrics.csv").open())]


def _assert_same_state(a, b):
    la, lb = jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves_with_path(b)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for (path, x), (_, y) in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, jax.tree_util.keystr(path)
        assert x.tobytes() == y.tobytes(), f"{jax.tree_util.keystr(path)} differs"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ref") / "run"
    result = train(Config.from_dict(TINY), run_dir=run_dir, progress=False)
    return run_dir, result


def test_checkpoint_holds_the_whole_state_and_keeps_the_newest(reference):
    run_dir, result = reference
    assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [480, 640]  # keep_checkpoints=2
    state, meta = _final(run_dir)
    _assert_same_state(state, jax.device_get(result.state))
    assert int(state.replay.current_index) == 640 % 1280 and int(state.env_steps) == 640
    assert meta["format_version"] == checkpointing.FORMAT_VERSION
    assert Config.from_dict(meta["config"]) == Config.from_dict(TINY)
    assert meta["versions"]["jax"] == jax.__version__
    np.testing.assert_array_equal(meta["metrics"]["eval_return"], result.metrics["eval_return"])


@pytest.mark.slow
def test_resume_in_fresh_processes_is_bitwise_and_runs_are_deterministic_across_processes(reference, tmp_path):
    ref_dir, _ = reference
    ref_state, _ = _final(ref_dir)
    # Resume: N steps in one process, N more in a fresh one (total_steps is a safe change), ending
    # as the run made in this process: bitwise, so runs are also deterministic across processes.
    proc = _cli(*_flags(**{**TINY, "total_steps": 320}), "--run-dir", "half", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert int(_final(tmp_path / "half")[0].env_steps) == 320
    proc = _cli("--resume", "half", "--total-steps", "640", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    state, meta = _final(tmp_path / "half")
    _assert_same_state(state, ref_state)
    assert _rows(tmp_path / "half") == _rows(ref_dir)
    record = json.loads((tmp_path / "half" / "config.json").read_text())["resumes"]
    assert record == meta["resumes"] == [{"at_env_steps": 320, "changed": {"total_steps": [320, 640]},
                                         "versions_changed": {}}]


def _steps(run_dir: Path) -> list[int]:
    folder = run_dir / "checkpoints"
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else []


def _assert_latest_loads_and_is_finite(run_dir: Path):
    if _steps(run_dir):
        state, _ = _final(run_dir)
        assert int(state.nonfinite) == 0
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(state) if np.issubdtype(x.dtype, np.floating))


def test_nan_reward_stops_the_run_naming_it_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    # probe_nan's reward is NaN on step 50 of every env: env step 50 * num_envs = 200, inside
    # the second chunk (160, 320]; the checkpoint after the first chunk is the last good one.
    run_dir = tmp_path / "nan"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}")
    (run_dir / "stale.txt").write_text("from an earlier run")  # --overwrite deletes a run folder
    nan = {k: v for k, v in TINY.items() if k != "env_kwargs"}  # the maze's settings are not the probe's
    code = cli.main(["train", *_flags(**{**nan, "env": "probe_nan"}), "--run-dir", str(run_dir), "--no-progress",
                     "--overwrite"])
    err = capsys.readouterr().err
    assert code == 1
    assert f"zospi: error: non-finite reward at env step 200; the run stopped (last good checkpoint: " \
           f"{(run_dir / 'checkpoints' / '160').resolve()})" in err
    assert _steps(run_dir) == [160]
    _assert_latest_loads_and_is_finite(run_dir)
    assert len(_rows(run_dir)) == 2  # the bad chunk's row is logged too, for the record
    assert not (run_dir / "stale.txt").exists()


def test_guard_names_each_non_finite_quantity_and_keeps_the_first():
    params = {"w": jnp.ones((2, 2))}
    finite = guards.nonfinite_mask(jnp.ones(4), jnp.zeros(3), params, params)
    assert int(finite) == 0
    bad_q = guards.nonfinite_mask(jnp.ones(4), jnp.array([0.0, 0.0, jnp.inf]), params, params)
    bad_critic = guards.nonfinite_mask(jnp.ones(4), jnp.array([jnp.nan, 0.0, 0.0]), params,
                                       {"w": jnp.array([[1.0, jnp.nan], [0.0, 0.0]])})
    assert guards.names(bad_q) == ["q_mean"]
    assert guards.message(bad_critic, 96) == "non-finite critic_loss, critic_params at env step 96"
    mask, step = guards.fold(jnp.zeros((), jnp.int32), jnp.full((), -1), bad_q, jnp.array(8))
    mask, step = guards.fold(mask, step, bad_critic, jnp.array(16))
    assert guards.names(mask) == ["q_mean"] and int(step) == 8


def test_safe_and_rejected_config_changes():
    saved = Config.from_dict(TINY)
    assert checkpointing.config_changes(saved, saved.replace(total_steps=960, keep_checkpoints=3)) == (
        [], {"total_steps": [640, 960], "keep_checkpoints": [2, 3]})
    rejected, _ = checkpointing.config_changes(saved, saved.replace(eval_every=320, actor_lr=3e-4))
    assert rejected == ["actor_lr", "eval_every"]
    unsized = Config.from_dict({**TINY, "buffer_size": 0})
    rejected, _ = checkpointing.config_changes(unsized, unsized.replace(total_steps=1280))
    assert rejected == ["total_steps (it sets the replay capacity while buffer_size is 0)"]
    assert checkpointing.due(0, 160, 160) and not checkpointing.due(160, 320, 400)
    assert checkpointing.due(320, 480, 400) and not checkpointing.due(0, 640, 0)


# --- bad resume input: a copy of the reference run folder, damaged as each case says --------------
# A damaged newest checkpoint is skipped for the one before it (tests/test_faults.py); these
# cases damage both (480 and 640), so that nothing can be resumed.
BOTH = ("480", "640")


def _truncate_state(run):
    for step in BOTH:
        for f in (run / "checkpoints" / step / "state").rglob("*"):
            if f.is_file() and f.parent.name == "d":
                f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _edit_meta(change, steps=("640",)):
    def edit(run):
        for step in steps:
            path = run / "checkpoints" / step / "meta" / "metadata"
            meta = json.loads(path.read_text())
            change(meta)
            path.write_text(json.dumps(meta))
    return edit


def _edit_config(run, **values):
    saved = json.loads((run / "config.json").read_text())
    saved["config"].update(values)
    (run / "config.json").write_text(json.dumps(saved))


def _no_change(run):
    pass


RESUME_BAD = [
    (["--resume", "missing"], _no_change, "run folder 'missing' does not exist"),
    (["--resume", "a_file"], _no_change, "'a_file' is not a folder"),
    (["--resume", "empty"], _no_change, "'empty' is not a zospi run folder (no config.json)"),
    (["--resume", "run"], lambda r: (r / "config.json").write_text("{oops"), "is not a zospi run config"),
    (["--resume", "run"], lambda r: (r / "config.json").write_text("[1, 2]"), "is not a zospi run config"),
    (["--resume", "run"], lambda r: _edit_config(r, gamma=2.0), "gamma must be in [0, 1)"),
    (["--resume", "run"], lambda r: _edit_config(r, algo="sax"), "algo must be one of"),
    (["--resume", "run"], _truncate_state, "checkpoints/640' cannot be read"),
    (["--resume", "run"], lambda r: [shutil.rmtree(r / "checkpoints" / s / "state") for s in BOTH],
     "; the 1 before it cannot be read either"),
    (["--resume", "run"], lambda r: [(r / "checkpoints" / s / "meta" / "metadata").write_text("{x") for s in BOTH],
     "cannot be read"),
    (["--resume", "run"], _edit_meta(lambda m: m.update(format_version=99)),
     "has format version 99, newer than the 1 this zospi-jax reads"),
    (["--resume", "run"], _edit_meta(lambda m: m.pop("format_version"), BOTH), "has no format version"),
    (["--resume", "run"], _edit_meta(lambda m: m.pop("config")), "holds no valid config"),
    (["--resume", "run", "--seed", "1"], _no_change, "with a different seed: these change shapes or results"),
    (["--resume", "run", "--actor-hidden", "32"], _no_change, "with a different actor_hidden"),
    (["--resume", "run", "--eval-every", "320"], _no_change, "with a different eval_every"),
    (["--resume", "run", "--algo", "td3", "--num-envs", "8"], _no_change, "with a different algo, algo_kwargs, num_envs"),
    (["--resume", "run", "--total-steps", "320"], _no_change, "total_steps (320) is below the checkpoint's 640"),
    (["--resume", "run", "--checkpoint-every", "-5"], _no_change, "checkpoint_every must be >= 0"),
    (["--resume", "run", "--run-dir", "other"], _no_change, "--resume continues RUN_DIR with its saved config"),
    (["--resume", "run", "--overwrite"], _no_change, "it takes no --run-dir, --preset, --config-file or --overwrite"),
    (["--resume", "run", "--config-file", "c.yaml"], _no_change, "it takes no --run-dir"),
    (["--run-dir", "run"], _no_change, "'run' already exists; choose another --run-dir, or pass --resume or"),
    (["--run-dir", "notes", "--overwrite"], _no_change, "--overwrite refuses to delete 'notes'"),
    (["--keep-checkpoints", "0", "--run-dir", "new"], _no_change, "keep_checkpoints must be a positive integer"),
]


@pytest.mark.parametrize("args,damage,message", RESUME_BAD)
def test_bad_resume_input_stops_cleanly_and_changes_nothing(reference, tmp_path, monkeypatch, capsys,
                                                                 args, damage, message):
    shutil.copytree(reference[0], tmp_path / "run")
    damage(tmp_path / "run")
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "thesis.tex").write_text("precious")
    (tmp_path / "c.yaml").write_text("seed: 1\n")
    monkeypatch.chdir(tmp_path)
    before = _tree_hash(tmp_path)
    try:
        code = cli.main(["train", *args, "--no-progress"])
    except SystemExit as exit_:  # tyro reports values it rejects itself, then exits 2
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    assert message in " ".join(err.split()), err
    assert len(err.strip().splitlines()) == 1, err  # one line: no library warning before it
    assert _tree_hash(tmp_path) == before


def test_python_api_rejects_a_used_run_folder_and_a_second_folder_for_a_resume(reference, tmp_path):
    used = tmp_path / "used"
    used.mkdir()
    (used / "metrics.csv").write_text("keep me")
    with pytest.raises(checkpointing.CheckpointError, match="already exists and is not empty"):
        train(Config.from_dict(TINY), run_dir=used, progress=False)
    with pytest.raises(checkpointing.CheckpointError, match="continues in its own folder"):
        train(Config.from_dict(TINY), run_dir=tmp_path / "elsewhere", resume_from=reference[0], progress=False)
    assert (used / "metrics.csv").read_text() == "keep me" and not (tmp_path / "elsewhere").exists()


OLD_RUN_CONFIG = Path(__file__).resolve().parents[1] / "docs" / "data" / "maze-default-job" / "config.json"
"""A run folder's config.json as an earlier version wrote it: every ZOSPI and ZOSPI-UCB setting a
flat field, no algo_kwargs."""


def _in_the_old_form(values: dict) -> dict:
    """``values`` (a ``Config.to_dict``) spelled as the earlier version spelled its fields."""
    config = Config.from_dict(values)
    old_keys = json.loads(OLD_RUN_CONFIG.read_text())["config"]

    def value(key, default):
        if key in values:
            return values[key]
        return getattr(config.algo_settings, key, default)  # the settings it stored as fields

    return {key: value(key, default) for key, default in old_keys.items()}


def test_a_run_folder_of_an_earlier_version_loads_resumes_and_evaluates(reference, tmp_path, capsys):
    ref_dir, _ = reference
    old_keys = json.loads(OLD_RUN_CONFIG.read_text())["config"]
    assert "n_global" in old_keys and "ensemble_size" in old_keys and "algo_kwargs" not in old_keys
    assert Config.from_dict(old_keys, drop_foreign=True) == Config()  # the default job's config, read today
    with pytest.raises(ConfigError, match="algo zospi does not declare ensemble_size"):  # only as a saved config
        Config.from_dict(old_keys)
    run = tmp_path / "old"
    train(Config.from_dict({**TINY, "total_steps": 320}), run_dir=run, progress=False)
    record = json.loads((run / "config.json").read_text())
    record["config"] = _in_the_old_form(record["config"])
    assert record["config"]["n_local"] == 4 and "algo_kwargs" not in record["config"]
    (run / "config.json").write_text(json.dumps(record))
    for meta_file in (run / "checkpoints").glob("*/meta/metadata"):
        meta = json.loads(meta_file.read_text())
        meta["config"] = _in_the_old_form(meta["config"])
        meta_file.write_text(json.dumps(meta))
    assert checkpointing.run_config(run) == Config.from_dict({**TINY, "total_steps": 320})
    assert cli.main(["train", "--resume", str(run), "--total-steps", "640", "--no-progress"]) == 0
    _assert_same_state(_final(run)[0], _final(ref_dir)[0])  # as the uninterrupted run of today
    assert _rows(run) == _rows(ref_dir)
    assert cli.main(["eval", str(run), "--episodes", "4"]) == 0
    assert "return" in capsys.readouterr().out
