"""gymnax tasks by name: the adapter keeps gymnax's dynamics, params and key, and splits its
``done`` into termination (the env's) and truncation (the time limit, via ``EpisodeWrapper``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")

from zospi_jax.envs import make_env  # noqa: E402
from zospi_jax import Config, ConfigError  # noqa: E402
from zospi_jax.trainer import make_trainer  # noqa: E402

PENDULUM, CAR = "gymnax/Pendulum-v1", "gymnax/MountainCarContinuous-v0"


def test_pendulum_steps_as_gymnax_does_and_its_time_limit_is_truncation():
    info = make_env(PENDULUM)
    assert (info.episode_length, info.action_low, info.action_high, info.observation_size) == (200, -2.0, 2.0, 3)
    env, params = gymnax.make("Pendulum-v1")
    key = jax.random.PRNGKey(3)
    state = info.env.reset(key)
    obs, inner = env.reset_env(jax.random.split(key)[0], params)
    np.testing.assert_allclose(state.obs, obs, rtol=1e-6)
    actions = jnp.linspace(-2.0, 2.0, 200)[:, None]

    def ours(s, a):
        s = info.env.step(s, a)
        return s, (s.obs, s.reward, s.done, s.info["truncation"], s.info["key"])

    def theirs(g, a):
        o, g, r, _, _ = env.step_env(jax.random.PRNGKey(0), g, a, params)
        return g, (o, r)

    _, (o1, r1, done, trunc, keys) = jax.jit(lambda s: jax.lax.scan(ours, s, actions))(state)
    _, (o2, r2) = jax.jit(lambda g: jax.lax.scan(theirs, g, actions))(inner)
    np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(r1, r2, rtol=1e-5, atol=1e-5)
    assert np.all(done[:-1] == 0) and done[-1] == 1  # the only end is the time limit ...
    assert np.all(trunc[:-1] == 0) and trunc[-1] == 1  # ... and it is marked as truncation
    assert len({tuple(k) for k in np.asarray(keys)}) == 200  # gymnax's key moves on every step


def test_mountain_car_goal_is_termination_not_truncation():
    info = make_env(CAR)
    assert (info.episode_length, info.action_low, info.action_high) == (999, -1.0, 1.0)
    state = info.env.reset(jax.random.PRNGKey(0))
    near_goal = state.pipeline_state.replace(position=jnp.asarray(0.449), velocity=jnp.asarray(0.05))
    after = jax.jit(info.env.step)(state.replace(pipeline_state=near_goal), jnp.ones(1))
    assert float(after.done) == 1.0 and float(after.info["truncation"]) == 0.0
    assert float(after.reward) == pytest.approx(100.0 - 0.1, abs=1e-4)
    far = jax.jit(info.env.step)(state, jnp.ones(1))
    assert float(far.done) == 0.0


def test_gymnax_params_are_env_kwargs_and_bad_ones_are_refused():
    trainer = make_trainer(Config(env=PENDULUM, env_kwargs={"max_torque": 1.0, "max_steps_in_episode": 50}))
    info = trainer.env_info
    assert (info.action_low, info.action_high, info.episode_length) == (-1.0, 1.0, 50)
    assert trainer.env_info.raw.params.max_torque == 1.0
    with pytest.raises(ConfigError, match="env 'gymnax/Pendulum-v1' takes no setting 'torque'; env_kwargs allowed: "
                                          "max_steps_in_episode, max_speed, max_torque, dt, g, m, l"):
        make_trainer(Config(env=PENDULUM, env_kwargs={"torque": 1.0}))


# Checked over seeds 0-3 (one vmapped population per algorithm; docs/results/baselines.md has the
# table, from experiments/baselines.py): seed 0's final greedy return at 20k steps is td3 -144,
# zospi -141, sac -137, against about -1200 for random actions. The test trains seed 0.
PENDULUM_RUN = dict(env=PENDULUM, total_steps=20_000, num_envs=4, eval_every=2000, start_steps=1000,
                    eval_episodes=16, batch_size=128, updates_per_step=4, actor_hidden=(64, 64),
                    critic_hidden=(64, 64))


PENDULUM_ALGOS = {"td3": {}, "zospi": dict(n_local=10, n_global=10), "sac": {}}  # zospi: 21 candidates (1-D action)


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(PENDULUM_ALGOS))
def test_pendulum_is_solved_within_20k_steps(algo, optimised):
    # In a fresh process at XLA's default LLVM level (the `optimised` fixture): 20k steps of
    # running, not compiling, as the maze learning tests.
    result = optimised(f"""
import json
from zospi_jax import Config, train
config = Config.from_dict(dict(algo={algo!r}, algo_kwargs={PENDULUM_ALGOS[algo]!r}, **{PENDULUM_RUN!r}))
print(json.dumps({{"final": train(config, progress=False).summary["final_eval_return"]}}))
""")
    assert result["final"] >= -250.0  # random actions: about -1200


@pytest.mark.slow
def test_mountaincar_script_in_its_smallest_setting(tmp_path):
    import csv
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import mountaincar

    args = mountaincar.Args(out=tmp_path, algos=("td3",), seeds=2, total_steps=1000, eval_every=500)
    finals = mountaincar.main(args)
    assert [(f["algo"], f["seed"]) for f in finals] == [("td3", 0), ("td3", 1)]
    rows = list(csv.DictReader((tmp_path / "returns.csv").open()))
    assert [int(r["env_steps"]) for r in rows] == [500, 1000, 500, 1000]
    provenance = json.loads((tmp_path / "provenance.json").read_text())
    assert provenance["versions"]["gymnax"] == "0.0.9" and provenance["config"]["td3"]["env"] == mountaincar.ENV
    table = (tmp_path / "table.md").read_text()
    again = mountaincar.report(args)  # the table rebuilt from returns.csv
    assert [f["final_return"] for f in again] == [f["final_return"] for f in finals]
    assert (tmp_path / "table.md").read_text() == table and "| td3 |" in table
