"""A run trained on an env object (``train(config, env=...)``) is evaluated from the command line:
its policy file records the env's import path, and ``zospi eval`` rebuilds the env from it."""

import json
import sys
import textwrap

import pytest

from zospi_jax import Config, train
from zospi_jax.cli import main

MODULE = textwrap.dedent('''
    """A user's env module, importable (on the path), defining an env class of its own."""
    import jax.numpy as jnp

    from zospi_jax.envs.probes import OneStepBandit


    class ShiftedBandit(OneStepBandit):
        """One step in the box [-2, 2] (given per dimension), reward 1 - (a - 1.5)^2: its best
        action lies outside [-1, 1]."""

        action_low, action_high = (-2.0,), (2.0,)

        def __init__(self):
            super().__init__("quadratic")
            self.reward_fn = lambda a: 1.0 - jnp.sum((a - 1.5) ** 2)
''')
RUN = dict(env="my_shifted_bandit", total_steps=64, eval_every=32, num_envs=4, start_steps=16, batch_size=8,
           eval_episodes=2, actor_hidden=(8,), critic_hidden=(8,), updates_per_step=1,
           algo_kwargs={"n_local": 2, "n_global": 2})


def test_a_run_on_an_importable_env_object_is_evaluated_from_the_cli(tmp_path, monkeypatch, capsys):
    (tmp_path / "my_bandits.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_bandits", None)
    import my_bandits

    run = tmp_path / "run"
    result = train(Config.from_dict(RUN), env=my_bandits.ShiftedBandit(), run_dir=run, progress=False)
    meta = json.loads((next((run / "policies").iterdir()) / "policy.json").read_text())
    assert meta["env"]["import_path"] == "my_bandits:ShiftedBandit"
    assert (meta["action_low"], meta["action_high"]) == (-2.0, 2.0)  # the env's box, which the actor squashes into
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "4"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("my_shifted_bandit: return ")
    assert "zospi: note: the run trained on an env object: rebuilt as my_bandits:ShiftedBandit()" in err
    saved = json.loads((run / "eval.json").read_text())
    # Greedy and one step: the rebuilt env, and the actor in the run's box, give the return the
    # run's last evaluation measured.
    assert saved["return_mean"] == pytest.approx(result.summary["final_eval_return"], abs=1e-5)


def test_a_run_on_an_env_object_without_an_import_path_is_one_error(tmp_path, capsys):
    from zospi_jax.envs.probes import OneStepBandit

    class Local(OneStepBandit):  # defined in a function: no import path
        pass

    run = tmp_path / "run"
    train(Config.from_dict(RUN), env=Local("quadratic"), run_dir=run, progress=False)
    capsys.readouterr()
    assert main(["eval", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "env object of class Local that has no import path" in err[0] and "--env" in err[0]
    assert main(["eval", str(run), "--env", "probe_quadratic", "--episodes", "2"]) == 0  # an env of the same sizes
