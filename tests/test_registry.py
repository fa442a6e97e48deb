"""Bring your own env: env objects in the Python API, the registry, env settings, per-dimension
action boxes, and diagnostics that come from the env."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

import zospi_jax.envs as envs
from zospi_jax.envs import EnvError, env_names, make_env, register_env, wrap_env
from zospi_jax import Config, ConfigError, train
from zospi_jax.config import check_env
from zospi_jax.trainer import make_trainer

LOW, HIGH = (-2.0, 0.0), (2.0, 1.0)
BEST = np.array([1.5, 0.8])


class BoxTarget(Env):
    """Never registered. One step from obs [1]: reward -(a0 - 1.5)^2 - 4 (a1 - 0.8)^2, then the env
    ends the episode itself (done, no truncation). Actions live in [-2, 2] x [0, 1]; the optimal
    return is 0, at a = (1.5, 0.8), and a uniform action's expected return is about -4.3."""

    action_low, action_high, episode_length = LOW, HIGH, 5

    def reset(self, rng):
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=None, obs=jnp.ones((1,), jnp.float32), reward=zero, done=zero, metrics={},
                     info={})

    def step(self, state, action):
        reward = -(action[0] - BEST[0]) ** 2 - 4.0 * (action[1] - BEST[1]) ** 2
        return state.replace(reward=reward.astype(jnp.float32), done=jnp.ones((), jnp.float32))

    def optimal_return(self) -> float:
        return 0.0

    @property
    def observation_size(self):
        return 1

    @property
    def action_size(self):
        return 2

    @property
    def backend(self):
        return "jax"


TINY = dict(env="box_target", total_steps=1600, eval_every=800, start_steps=400, num_envs=8, eval_episodes=4,
            batch_size=64, updates_per_step=2, actor_hidden=(16,), critic_hidden=(32, 32), n_local=8, n_global=16)


def _replay_actions(config, env, steps):
    trainer, hp = make_trainer(config, env=env), config.hyperparams()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    state, _ = jax.jit(lambda s: trainer.iterate(s, hp, steps))(state)
    exp = jax.device_get(state.replay.experience)
    return exp.action[0, : steps * config.num_envs], exp.terminated[0, : steps * config.num_envs]


def test_an_unregistered_env_object_trains_to_its_optimum_in_its_own_box(tmp_path):
    config = Config.from_dict(TINY)
    result = train(config, env=BoxTarget(), run_dir=tmp_path / "run", progress=False)
    assert result.summary["env_class"] == "BoxTarget" and result.summary["optimal_return"] == 0.0
    assert result.summary["final_eval_return"] > -0.1  # uniform actions: about -4.3
    action = np.asarray(make_trainer(config, env=BoxTarget()).policy(result.state.actor_params,
                                                                      result.state.obs_stats, jnp.ones(1)))
    np.testing.assert_allclose(action, BEST, atol=0.3)
    import json

    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["config"]["env"] == "box_target" and saved["env_class"] == "BoxTarget"


def test_env_object_that_ends_its_episodes_stores_termination_and_its_actions_stay_in_the_box():
    # 20 iterations of uniform actions (start_steps), then 20 of the actor plus noise of 5 half-ranges.
    config = Config.from_dict({**TINY, "algo": "td3", "start_steps": 160, "expl_noise": 5.0}, drop_foreign=True)
    actions, terminated = _replay_actions(config, BoxTarget(), 40)
    assert np.all(terminated == 1.0)  # done from the env itself is termination, not truncation
    assert np.all(actions >= np.array(LOW)) and np.all(actions <= np.array(HIGH))
    uniform, noisy = actions[:160], actions[160:]
    assert uniform[:, 0].min() < -1.8 and uniform[:, 0].max() > 1.8 and uniform[:, 1].max() > 0.9
    assert np.mean(np.isclose(uniform, np.array(LOW)) | np.isclose(uniform, np.array(HIGH))) < 0.01
    for d in range(2):  # the noise is scaled per axis, then clipped: it pins most actions to the ends
        assert np.mean(np.isclose(noisy[:, d], LOW[d]) | np.isclose(noisy[:, d], HIGH[d])) > 0.8, d


def test_actor_outputs_span_the_box_on_each_axis():
    from zospi_jax.core.networks import Actor

    actor = Actor((8,), 2, LOW, HIGH)
    params = actor.init(jax.random.PRNGKey(0), jnp.ones(3))
    obs = 100.0 * jax.random.normal(jax.random.PRNGKey(1), (512, 3))  # saturates the tanh
    out = np.asarray(actor.apply(params, obs))
    for d in range(2):
        assert out[:, d].min() == pytest.approx(LOW[d], abs=1e-3)
        assert out[:, d].max() == pytest.approx(HIGH[d], abs=1e-3)


def test_sampler_and_target_actions_stay_in_a_per_dimension_box():
    from zospi_jax.core.bootstrap import uniform_target_actions
    from zospi_jax.core.sampling import sample_candidates

    low, high = jnp.asarray(LOW), jnp.asarray(HIGH)
    cand = np.asarray(sample_candidates(jax.random.PRNGKey(0), jnp.array([1.9, 0.95]), n_local=500, n_global=500,
                                        local_std=0.3, local_dist="gaussian", action_low=low, action_high=high))
    assert np.all(cand >= np.array(LOW)) and np.all(cand <= np.array(HIGH))
    local, global_ = cand[1:501], cand[501:]
    # local std is 0.3 of each axis' half-range: 0.6 on the first axis, 0.15 on the second
    assert np.std(local[local[:, 0] < 2.0, 0] - 1.9) > 2 * np.std(local[local[:, 1] < 1.0, 1] - 0.95)
    assert global_[:, 0].min() < -1.9 and global_[:, 1].max() > 0.95 and global_[:, 1].min() < 0.05
    target = np.asarray(uniform_target_actions(jax.random.PRNGKey(1), 2, 4, 100, 2, low, high))
    assert np.all(target >= np.array(LOW)) and np.all(target <= np.array(HIGH)) and target[..., 0].min() < -1.5


def test_registered_factory_with_settings_and_unknown_names_or_settings_refused():
    register_env("box_target_test", lambda scale=1.0: BoxTarget(), episode_length=7, action_low=LOW,
                 action_high=HIGH, overwrite=True)
    assert "box_target_test" in env_names()
    info = make_env("box_target_test", env_kwargs={"scale": 2.0})
    assert (info.episode_length, info.action_low, info.action_high) == (7, LOW, HIGH)
    check_env(Config(env="box_target_test", env_kwargs={"scale": 3}))
    with pytest.raises(ConfigError, match="takes no setting 'size'; env_kwargs allowed: scale"):
        check_env(Config(env="box_target_test", env_kwargs={"size": 3}))
    with pytest.raises(ConfigError, match="unknown env 'box_targt_test'; did you mean box_target_test"):
        check_env(Config(env="box_targt_test"))
    with pytest.raises(EnvError, match="already registered"):
        register_env("box_target_test", BoxTarget, episode_length=3)
    with pytest.raises(EnvError, match="has 3 entries; the env has 2 actions"):
        wrap_env(BoxTarget(), action_low=(-1.0, -2.0, -1.0), action_high=1.0)
    with pytest.raises(EnvError, match="must be a brax.envs.base.Env"):
        wrap_env(object())


def test_an_env_setting_must_have_the_type_of_its_default():
    register_env("box_target_typed", lambda scale=1.0, repeats=2, flag=False, label="a", free=None: BoxTarget(),
                 episode_length=7, action_low=LOW, action_high=HIGH, overwrite=True)
    check_env(Config(env="box_target_typed", env_kwargs={"scale": 3, "repeats": 4, "flag": True, "label": "b",
                                                          "free": "anything"}))  # an int is a number too
    envs.check_env_kwargs("box_target_typed", {"scale": np.float32(0.5), "repeats": np.int64(3)})
    for key, value, wanted in (("scale", "abc", "a number"), ("scale", True, "a number"),
                               ("repeats", 1.5, "an integer"), ("repeats", False, "an integer"),
                               ("flag", 1, "true or false"), ("label", 3, "text")):
        with pytest.raises(ConfigError, match=f"env 'box_target_typed' setting {key} takes {wanted} "
                                              fr"\(its default is .*\), got {value!r}$"):
            check_env(Config(env="box_target_typed", env_kwargs={key: value}))
    # Settings behind **kwargs: gymnax's EnvParams fields and a brax class's own (and PipelineEnv's).
    with pytest.raises(ConfigError, match="setting max_steps_in_episode takes an integer"):
        check_env(Config(env="gymnax/Pendulum-v1", env_kwargs={"max_steps_in_episode": 2.5}))
    with pytest.raises(ConfigError, match="setting terminate_when_unhealthy takes true or false"):
        check_env(Config(env="hopper", env_kwargs={"terminate_when_unhealthy": 0}))
    with pytest.raises(ConfigError, match="takes no setting 'n_frame'; .* n_frames, debug$"):
        check_env(Config(env="hopper", env_kwargs={"n_frame": 2}))
    check_env(Config(env="hopper", env_kwargs={"n_frames": 2, "reset_noise_scale": 0}))


def test_env_kwargs_are_canonical_hashable_and_round_trip_through_json_and_tyro():
    import tyro

    from zospi_jax.run.population import group_members

    a = Config(env_kwargs={"step_penalty": 0.5, "size": 16})
    b = Config(env_kwargs=("size=16", "step_penalty=0.5"))
    assert a == b and a.env_kwargs == ("size=16", "step_penalty=0.5") and hash(a.env_kwargs) == hash(b.env_kwargs)
    assert a.env_settings == {"size": 16, "step_penalty": 0.5}
    assert Config.from_dict(a.to_dict()) == a
    assert Config.from_dict({"env_kwargs": {"size": 16, "step_penalty": 0.5}}) == a
    assert tyro.cli(Config, args=["--env-kwargs", "size=16", "step_penalty=0.5"]) == a
    assert group_members([a, b, Config(env_kwargs={"size": 8})]) == [[0, 1], [2]]
    assert make_trainer(Config(env_kwargs={"size": 8})).env_info.episode_length == 16  # the maze's 2N
    assert Config(env_kwargs={"flag": True, "name": "x"}).env_settings == {"flag": True, "name": "x"}


def test_maze_diagnostics_come_from_the_env_and_a_plain_env_offers_none():
    from zospi_jax.envs.protocols import KnownOptimum, PolicyFigure, PolicyScores
    from zospi_jax.analysis import diagnostics

    maze = make_env(envs.MAZE, env_kwargs={"size": 4}).raw
    assert isinstance(maze, KnownOptimum) and isinstance(maze, PolicyScores) and isinstance(maze, PolicyFigure)
    for name in envs.PROBE_ENVS:
        raw = make_env(name).raw
        assert not isinstance(raw, (KnownOptimum, PolicyScores, PolicyFigure)), name
    trainer = make_trainer(Config.from_dict({**TINY, "total_steps": 800}), env=BoxTarget())
    state = trainer.init(jax.random.PRNGKey(0), trainer.config.hyperparams())
    assert diagnostics.summary(trainer, state) == {"optimal_return": 0.0}


def test_zospi_envs_lists_every_registered_env_from_declared_facts(capsys, monkeypatch):
    from zospi_jax.cli import main

    built = []
    make = envs.registry.make_env
    monkeypatch.setattr(envs.registry, "make_env", lambda name, **kw: built.append(name) or make(name, **kw))
    assert main(["envs"]) == 0
    assert all(envs.get_spec(name).facts is None for name in built)  # other tests' envs without facts
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
    assert set(env_names()) <= set(rows)
    assert rows["gymnax/Pendulum-v1"][1:4] == ["3", "1", "200"] and rows["gymnax/Pendulum-v1"][-1] == "gymnax"
    assert rows["hopper"][1:4] == ["11", "3", "1000"] and rows["hopper"][-1] == "brax"
    assert rows[envs.MAZE][1:4] == ["2", "2", "64"] and rows[envs.MAZE][-1] == "zospi_jax"


def test_declared_facts_of_every_built_in_env_are_those_of_the_built_env_and_its_traced_reset():
    # Builds all of them: about 10 s on 2 cores, most of it the five brax tasks' MuJoCo models.
    built_in = [n for n in env_names() if envs.get_spec(n).source in ("zospi_jax", "brax", "gymnax")]
    assert len(built_in) >= 12
    for name in built_in:
        assert envs.get_spec(name).facts is not None, name
        declared, info = envs.describe(name), make_env(name)
        obs = jax.eval_shape(info.env.reset, jax.random.PRNGKey(0)).obs
        assert obs.shape == (declared["observation_size"],), name
        assert declared["action_size"] == info.env.action_size == info.raw.action_size, name
        assert (declared["episode_length"], declared["action_low"], declared["action_high"]) == (
            info.episode_length, info.action_low, info.action_high), name


def test_zospi_envs_builds_an_env_given_by_name_and_refuses_an_unknown_one(capsys):
    from zospi_jax.cli import main

    register_env("box_target_facts", BoxTarget, episode_length=5, action_low=LOW, action_high=HIGH, overwrite=True,
                 facts=envs.EnvFacts(3, 2))  # wrong on purpose: --env builds it and shows the real sizes
    assert envs.describe("box_target_facts")["observation_size"] == 3
    assert main(["envs", "--env", "box_target_facts"]) == 0
    (row,) = capsys.readouterr().out.splitlines()[1:]
    assert row.split()[:4] == ["box_target_facts", "1", "2", "5"] and "[(-2, 0), (2, 1)]" in row
    assert main(["envs", "--env", "box_targt_facts"]) == 2
    assert "unknown env 'box_targt_facts'; did you mean box_target_facts" in capsys.readouterr().err
    with pytest.raises(EnvError, match="must give the time limit and action box"):
        register_env("box_target_no_box", BoxTarget, episode_length=5, action_low=None, facts=envs.EnvFacts(1, 2))


def test_a_population_trains_on_an_env_object():
    from zospi_jax.run.population import member_metrics, train_population

    config = Config.from_dict({**TINY, "algo": "td3", "total_steps": 160, "eval_every": 80, "start_steps": 80,
                               "updates_per_step": 1, "batch_size": 16}, drop_foreign=True)
    metrics = member_metrics(train_population(config, seeds=[0, 1], env=BoxTarget()))
    assert sorted(metrics) == [0, 1] and all(m["env_steps"].tolist() == [80, 160] for m in metrics.values())
    assert all(np.all(m["eval_return"] <= 0.0) for m in metrics.values())  # the optimum is 0
