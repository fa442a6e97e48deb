"""Bad input at the command line, as a new user types it: every case is one ``zospi: error: ...``
line on standard error and exit status 2, before anything compiles, with nothing written (run in
this process; tests/test_config.py runs one of each kind as a real subprocess, to check for
tracebacks)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from zospi_jax import Config, ConfigError, cli
from zospi_jax.storage.checkpointing import write_run_config

BAD = [
    ("train --total-steps -5", "total_steps must be a positive integer, got -5"),
    ("train --num-envs 0", "num_envs must be a positive integer, got 0"),
    ("train --gamma 1.5", "gamma must be in [0, 1), got 1.5"),
    ("train --actor-hidden 0", "actor_hidden and critic_hidden must be non-empty lists of positive widths"),
    ("train --score-dtype float16", "algo zospi: setting score_dtype must be one of float32, bfloat16; got 'float16'"),
    ("train --totl-steps 5", "unrecognized option(s) --totl-steps, 5 (did you mean --total-steps"),
    ("train --algo nosuch", "got 'nosuch' (an algorithm of your own: import its module first, or give zospi --plugin "
                            "MODULE_OR_FILE)"),
    ("train --algo sax", "did you mean sac?"),
    ("train --total-steps 2000", "total_steps (2000) must be a multiple of eval_every (4000)"),
    ("train --total-steps 12000 --start-steps 12000", "start_steps (12000) must be below total_steps (12000)"),
    ("train --total-steps 2001", "total_steps (2001) must be a multiple of num_envs (8)"),
    ("train --num-envs 3", "eval_every (4000) must be a multiple of num_envs (3): a chunk is whole vectorised steps of "
                           "num_envs interactions (e.g. --eval-every 3000)"),
    ("train --env hoper", "unknown env 'hoper'; did you mean hopper?"),
    ("train --env-kwargs sise=8", "takes no setting 'sise'; env_kwargs allowed: size, step_penalty"),
    ("train --eps-uniform 2", "eps_uniform is a probability and must be in [0, 1], got 2.0"),
    ("train --tau 0", "tau must be in (0, 1], got 0.0"),
    ("train --actor-lr -1", "actor_lr must be a positive finite number, got -1.0"),
    ("train --batch-size 100000", "batch_size (100000) must not exceed the replay capacity (48000"),
    ("train --config-file missing.yaml", "config file 'missing.yaml' does not exist"),
    ("train --config-file bad.yaml", "config file 'bad.yaml' is not valid YAML/JSON"),
    ("train --resume nosuchdir", "run folder 'nosuchdir' does not exist"),
    ("train --resume norun", "nothing to resume: "),
    ("train --start-over", "--start-over goes with --resume RUN_DIR"),
    ("train --backend generalized --mjx-solver cg", "apply to brax tasks on the mjx backend only"),
    ("train --backend nosuch", "backend must be one of mjx, generalized, positional, spring; got 'nosuch'"),
    ("train --num-envs abc", "--num-envs: invalid literal for int() with base 10: 'abc'"),
    ("train --run-dir existing", "run folder 'existing' already exists"),
    ("train --resume norun --preset authors", "--resume continues RUN_DIR with its saved config"),
    ("train --algo-kwargs nosuch=1", "unknown config key(s) 'nosuch'"),
    ("train --n-local -1", "algo zospi: n_local must be >= 0, got -1"),
    ("train --algo zospi_ucb --ensemble-size 1", "algo zospi_ucb: ensemble_size must be >= 2"),
    ("train --eval-episodes 0", "eval_episodes must be a positive integer, got 0"),
    ("train --preset nosuch", "unknown preset 'nosuch'; available presets:"),
    ("train --local-std 0", "algo zospi: local_std must be a positive finite number, got 0.0"),
    ("train --actor-every 0", "algo zospi: actor_every must be a positive integer"),
    ("train --algo td3 --target-every 0", "algo td3: target_every must be a positive integer"),
    ("train --zo-search nope", "setting zo_search must be one of sample, refine; got 'nope'"),
    ("train --keep-checkpoints 0", "keep_checkpoints must be a positive integer, got 0"),
    ("train --episode-length -1", "episode_length must be >= 0, got -1"),
    ("train --algo td3 --algo-kwargs n_local=10", "algo td3 does not declare n_local: a setting of zospi, zospi_ucb"),
    ("train --algo sac --n-global 10", "algo sac does not declare n_global: a setting of zospi, zospi_ucb"),
    ("train --algo zospi_ucb --perturb-phi 0.05", "algo zospi_ucb does not declare perturb_phi: a setting of zospi"),
    ("train --config-file td3.yaml", "algo td3 does not declare n_global: a setting of zospi, zospi_ucb"),
    ("bench --algo ddpg --zo-mask", "algo ddpg does not declare zo_mask: a setting of zospi, zospi_ucb"),
    ("bench --population 0", "--population must be >= 1, got 0"),
    ("bench --against nosuch", "--against: unknown algorithm 'nosuch'"),
    ("eval nosuchdir", "'nosuchdir' does not exist"),
    ("frobnicate", "unknown command 'frobnicate'"),
    ("train --reset-redraw nope", "unrecognized option(s) --reset-redraw, nope"),
    ("train --config-file unknown.yaml", "unknown config key(s) 'nonsense'"),
    ("train --config-file bad.json", "config file 'bad.json' is not valid YAML/JSON"),
    ("train --resume existing", "'existing' is not a zospi run folder (no config.json)"),
    ("train --env gymnax/Pendulum", "unknown env 'gymnax/Pendulum'; did you mean gymnax/Pendulum-v1?"),
    ("train --env-kwargs size=1", "env 'four_solution_maze' with env_kwargs {'size': 1}: maze size must be an integer >= 2"),
    ("envs extra", "zospi envs: unrecognized arguments: extra (zospi envs --help)"),
    ("eval", "zospi eval: the following arguments are required: RUN_DIR"),
    ("eval existing --chekpoint 5", "unrecognized arguments: --chekpoint 5 (did you mean --checkpoint?)"),
    ("compare", "zospi compare: the following arguments are required: RUN_DIR"),
    ("sweep", "Missing from zospi sweep: FILE"),
    ("sweep nosuch.yaml", "sweep file: 'nosuch.yaml' does not exist"),
    ("sweep sweep.yaml --outt d", "unrecognized option(s) --outt, d (did you mean --out?)"),
]


def _run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exit_:
            code = exit_.code
    return code, err.getvalue()


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_every_bad_input_is_one_error_line_and_exit_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing").mkdir()
    (tmp_path / "existing" / "metrics.csv").write_text("env_steps,eval_return\n1,2\n")
    (tmp_path / "bad.yaml").write_text("total_steps: [unclosed\n")
    (tmp_path / "unknown.yaml").write_text("nonsense: 1\n")
    (tmp_path / "bad.json").write_text('{"seed": 1,}')
    (tmp_path / "sweep.yaml").write_text("base: {}\n")
    (tmp_path / "td3.yaml").write_text("algo: td3\nn_global: 10\n")  # the file's own algorithm: explicit
    (tmp_path / "norun").mkdir()
    write_run_config(tmp_path / "norun", Config(), {}, [])  # a run folder whose checkpoints are gone
    before = _tree(tmp_path)
    wrong = []
    for case, message in BAD:
        code, err = _run(case.split())
        lines = err.strip().splitlines()
        if code != 2 or len(lines) != 1 or not lines[0].startswith("zospi: error: ") or message not in lines[0]:
            wrong.append((case, code, err))
    assert not wrong, wrong
    assert len(BAD) >= 30
    assert _tree(tmp_path) == before and not (tmp_path / "runs").exists()


def test_the_error_box_of_the_parser_reads_as_one_line_in_both_drawings():
    unicode = ("╭─ Unrecognized options ──────────╮\n│ Unrecognized options: --totl-steps │\n│ ─────────── │\n"
               "│ Perhaps you meant:                │\n│     --total-steps INT             │\n│         Interactions.   │\n"
               "│ ─────────── │\n│ For full helptext, run zospi train --help │\n╰───────────╯\n")
    plain = (" Value error   \n -------------- \n  Error parsing Config: gamma must be in [0, 1),  \n  got 1.5 \n"
             "  --------------\n  For full helptext, see zospi train --help  \n")
    assert cli.tyro_error_line(unicode) == "unrecognized option(s) --totl-steps (did you mean --total-steps?)"
    assert cli.tyro_error_line(plain) == "gamma must be in [0, 1), got 1.5"


@pytest.mark.parametrize("argv", [["train", "--help"], ["bench", "--help"]])
def test_help_still_prints_and_exits_0(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 0 and "--total-steps" in capsys.readouterr().out


def test_make_env_takes_a_config_or_a_name_and_says_which():
    from zospi_jax.envs import EnvError, make_env

    info = make_env(Config(env_kwargs={"size": 8}))
    assert info.episode_length == 16 and info.observation_size == 2
    with pytest.raises(EnvError, match="takes an env name \\(str\\) or a Config, got int"):
        make_env(3)


def test_the_final_line_keeps_a_small_return_readable():
    assert cli.return_text(0.988) == "0.988" and cli.return_text(536.24) == "536.2" and cli.return_text(-12.345) == "-12.35"


def test_zospi_algos_lists_each_algorithms_schedule_settings_and_diagnostics(capsys):
    assert cli.main(["algos"]) == 0
    out = capsys.readouterr().out
    blocks = {line.split()[0]: [] for line in out.splitlines()[1:] if not line.startswith(" ")}
    name = None
    for line in out.splitlines()[1:]:
        name = line.split()[0] if not line.startswith(" ") else name
        blocks[name].append(line)
    text = {k: "\n".join(v) for k, v in blocks.items()}
    assert "actor_every=1" in text["zospi"] and "target_every=2" in text["zospi"]
    assert "actor_every=2" in text["td3"] and "target_every=2" in text["td3"]
    assert "actor_every=1" in text["zospi_ucb"] and "target_every=1" in text["zospi_ucb"]
    assert "diagnostics (metrics.csv columns): actor_q, q_gap" in text["td3"]
    assert "zo_from_global" in text["zospi"]


def test_a_shape_error_in_a_users_algorithm_is_one_error_before_anything_is_written(tmp_path, monkeypatch, capsys):
    """The program is traced abstractly before it compiles: a user's loss that indexes past its
    candidates fails there, as one error naming the algorithm and its line, before any folder."""
    import jax.numpy as jnp

    from zospi_jax import train
    from zospi_jax.algos import Algorithm, Schedule, make_policy_next_value

    def make_broken_loss(nets, config):
        def broken_loss(actor_params, view, obs, key, hp):
            action = nets.actor.apply(actor_params, obs)
            return jnp.mean(action @ jnp.ones((7, 3))), {}  # the maze has 2 action dimensions, not 7
        return broken_loss

    from zospi_jax.algos import registry

    broken = Algorithm(name="broken_k", summary="a shape error", schedule=lambda c: Schedule(num_critics=2),
                       make_actor_loss=make_broken_loss,
                       make_next_value=lambda nets, c: make_policy_next_value(nets, smoothing=False))
    monkeypatch.setitem(registry._REGISTRY, "broken_k", broken)  # registered for this test only
    small = dict(algo="broken_k", env_kwargs={"size": 8}, total_steps=64, eval_every=32, num_envs=4, start_steps=16,
                 batch_size=8, eval_episodes=1, actor_hidden=(8,), critic_hidden=(8,))
    with pytest.raises(ConfigError, match=r"algo broken_k on env four_solution_maze: the training program does not "
                                          r"trace \(at test_bad_inputs.py:\d+, in broken_loss\)"):
        train(Config.from_dict(small), run_dir=tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    flags = ["--algo", "broken_k", "--env-kwargs", "size=8", "--total-steps", "64", "--eval-every", "32",
             "--num-envs", "4", "--start-steps", "16", "--batch-size", "8", "--eval-episodes", "1",
             "--actor-hidden", "8", "--critic-hidden", "8", "--run-dir", "cli-run", "--no-progress"]
    assert cli.main(["train", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("zospi: error: algo broken_k") and "training broken_k" not in err[0]
    assert not (tmp_path / "cli-run").exists()


def test_a_preset_or_file_for_another_algorithm_runs_with_one_note_naming_what_it_drops(tmp_path, monkeypatch):
    """A preset (or a config file) written for ZOSPI, run with --algo td3: its ZOSPI settings are
    not TD3's, so they are dropped with one note line, and the run is TD3 with the shared values."""
    from zospi_jax.cli import _layered_config

    monkeypatch.chdir(tmp_path)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        config = _layered_config("authors", None, ["--algo", "td3"])
    (line,) = err.getvalue().splitlines()
    assert line.startswith("zospi: note: preset authors: dropped ") and "n_global" in line and "perturb_phi" in line
    assert "which algo td3 does not declare" in line
    authors = Config.from_preset("authors")
    assert config.algo == "td3" and config.algo_kwargs == () and config.actor_lr == authors.actor_lr
    (tmp_path / "zospi.yaml").write_text("algo: zospi\nn_global: 10\nbatch_size: 32\n")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        config = _layered_config(None, "zospi.yaml", ["--algo=ddpg"])
    assert "config file zospi.yaml: dropped n_global" in err.getvalue() and config.batch_size == 32
    assert config.algo == "ddpg"
    with pytest.warns(UserWarning, match="preset authors: dropped .*which algo sac does not declare"):
        assert Config.from_preset("authors", algo="sac").algo == "sac"


def test_changing_the_algorithm_keeps_the_settings_both_declare_and_drops_the_rest():
    zospi = Config(algo_kwargs=dict(n_global=10, actor_every=2))
    assert zospi.replace(algo="td3").algo_kwargs == ()  # actor_every=2 is TD3's default
    assert zospi.replace(algo="zospi_ucb").algo_kwargs == ("actor_every=2", "n_global=10")
    with pytest.raises(ConfigError, match="algo td3 does not declare n_local"):
        zospi.replace(algo="td3").with_settings(n_local=3)
