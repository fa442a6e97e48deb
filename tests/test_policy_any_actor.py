"""A saved policy is its algorithm's: an actor of any parameter structure saves, loads, evaluates
and renders, and a policy that could not be saved stops the run before it trains. Nothing reads
parameter names (the algorithm's ``make_actor`` and ``policy_params`` say everything)."""

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config, ConfigError, train
from zospi_jax.algos import get_algorithm, register_algorithm

TINY = dict(total_steps=64, eval_every=32, start_steps=32, num_envs=4, batch_size=8, buffer_size=64,
            env_kwargs={"size": 8}, critic_hidden=(8,), eval_episodes=2)


class OddActor(nn.Module):
    """An actor of its own shape: an encoder, a head and a temperature nobody else names."""

    action_size: int
    low: float
    high: float

    @nn.compact
    def __call__(self, obs):
        z = jnp.tanh(nn.Dense(12, name="encoder")(obs))
        scale = self.param("temperature", nn.initializers.ones, ())
        a = jnp.tanh(nn.Dense(self.action_size, name="head")(z) * scale)
        return self.low + (self.high - self.low) * (a + 1.0) / 2.0


def odd_actor(config, action_size, low, high):
    return OddActor(action_size, float(np.min(low)), float(np.max(high)))


register_algorithm(dataclasses.replace(get_algorithm("td3"), name="odd_actor_td3", make_actor=odd_actor),
                   replace=True)
register_algorithm(dataclasses.replace(get_algorithm("td3"), name="unsaveable_td3", make_actor=odd_actor,
                                       policy_params=lambda params: params["params"]["MLP_0"]), replace=True)


def test_an_actor_of_any_structure_saves_loads_evaluates_and_renders(tmp_path):
    from zospi_jax.analysis.evaluate_saved import evaluate_saved
    from zospi_jax.analysis.render import render_frames
    from zospi_jax.storage.policy import load_policy, read_policy

    result = train(Config.from_dict(dict(algo="odd_actor_td3", **TINY)), run_dir=tmp_path / "run", progress=False)
    assert set(result.state.actor_params["params"]) == {"encoder", "head", "temperature"}
    act, config = load_policy(tmp_path / "run")
    obs = jnp.array([[0.3, -0.2]])
    assert config.algo == "odd_actor_td3" and read_policy(tmp_path / "run").layout == "policy"
    np.testing.assert_allclose(act(obs), odd_actor(None, 2, -1.0, 1.0).apply(result.state.actor_params, obs),
                               rtol=1e-6)
    assert evaluate_saved(tmp_path / "run", episodes=2)["episodes"] == 2
    frames, _ = render_frames(tmp_path / "run", episodes=4, width=32, height=32)
    assert len(frames) > 0


def test_a_policy_that_could_not_be_saved_stops_the_run_before_it_trains(tmp_path):
    with pytest.raises(ConfigError, match="algo unsaveable_td3: policy_params fails on the actor's parameters"):
        train(Config.from_dict(dict(algo="unsaveable_td3", **TINY)), run_dir=tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
