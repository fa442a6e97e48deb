"""A user's own algorithm, registered from outside the package, trained like a built-in.

``top_k_zospi`` regresses pi(s) onto the mean of its k best candidates instead of the single best
one. It is written here, in a test file, exactly as a user would write it (docs/design.md shows the
same code): one Algorithm, one register_algorithm call, nothing edited inside zospi_jax/.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config, train
from zospi_jax import ConfigError
from zospi_jax.algos import SMOOTHING_TRACED, Algorithm, Schedule, TargetSmoothing, make_policy_next_value, register_algorithm
from zospi_jax.algos import AlgorithmError, algorithm_names
from zospi_jax.algos.zospi import CandidateSettings
from zospi_jax.core.networks import score_candidates
from zospi_jax.core.sampling import sample_candidates


@dataclass(frozen=True)
class TopKSettings(TargetSmoothing, CandidateSettings):
    """TD3's target smoothing, where ZOSPI's candidates come from (n_local, n_global, local_std, ...),
    and k: every setting the loss and the target below read, and no other."""

    k: int = 4
    """How many of the best candidates pi(s) is regressed onto (their mean)."""

    def __post_init__(self):
        super().__post_init__()
        if self.k < 1:
            raise ValueError(f"setting k must be >= 1, got {self.k}")


def make_top_k_actor_loss(nets, config):
    settings = config.algo_settings
    k = settings.k

    def top_k_actor_loss(actor_params, view, obs, key, hp):
        current = nets.actor.apply(actor_params, obs)
        keys = jax.random.split(key, obs.shape[0])
        candidates = jax.vmap(lambda kk, a: sample_candidates(
            kk, a, local_std=hp.algo["local_std"], action_low=nets.action_low, action_high=nets.action_high,
            **settings.candidate_kwargs(nets.actor.action_size)))(keys, jax.lax.stop_gradient(current))  # [B, C, A]
        q = score_candidates(jnp.float32, view.critic, obs, candidates)[0]            # first critic: [B, C]
        top_q, top = jax.lax.top_k(q, k)                                              # [B, k]
        target = jnp.mean(jnp.take_along_axis(candidates, top[..., None], axis=1), axis=1)
        return jnp.mean(jnp.sum((current - target) ** 2, axis=-1)), {"q": jnp.mean(top_q)}

    return top_k_actor_loss


TOP_K = Algorithm(
    name="top_k_zospi",
    summary="zospi regressing onto the mean of its k best candidates",
    schedule=lambda config: Schedule(num_critics=2, target_every=2),  # the targets every 2 updates, as ZOSPI
    make_actor_loss=make_top_k_actor_loss,
    make_next_value=lambda nets, config: make_policy_next_value(nets, smoothing=True),
    settings=TopKSettings,
    traced=("local_std",) + SMOOTHING_TRACED,  # swept inside one compiled call, like ZOSPI's
    scored_actions=lambda config: config.algo_settings.num_candidates,
)
register_algorithm(TOP_K, replace=True)  # replace: a second import of this file registers it again

PROBE = dict(env="probe_quadratic", num_envs=8, total_steps=4000, eval_every=1000, start_steps=1000, batch_size=64,
             updates_per_step=4, eval_episodes=4, n_local=16, n_global=16, actor_hidden=(32, 32),
             critic_hidden=(32, 32))


def test_a_registered_algorithm_is_listed_validated_and_refuses_a_clash():
    assert "top_k_zospi" in algorithm_names()
    assert Config(algo="top_k_zospi", algo_kwargs={"k": 2}).algo_settings == TopKSettings(k=2)
    assert Config(algo="top_k_zospi", algo_kwargs=dict(k=2, n_global=8)).algo_settings == TopKSettings(k=2, n_global=8)
    with pytest.raises(ConfigError, match="setting k must be >= 1"):
        Config(algo="top_k_zospi", algo_kwargs={"k": 0})
    with pytest.raises(ConfigError, match="did you mean top_k_zospi"):
        Config(algo="top_k_zosp")
    with pytest.raises(AlgorithmError, match="registered already"):
        register_algorithm(TOP_K)
    # It takes the settings it reads and no more: the zeroth-order step's own switches are refused.
    for name, value in (("zo_search", "refine"), ("zo_mask", True), ("score_dtype", "bfloat16")):
        with pytest.raises(ConfigError, match=f"algo top_k_zospi does not declare {name}: a setting of zospi, zospi_ucb"):
            Config(algo="top_k_zospi", algo_kwargs={name: value})
    assert set(TopKSettings.__dataclass_fields__) == {"k", "target_noise", "target_noise_clip", "n_local", "n_global",
                                                     "local_dist", "local_std", "global_range",
                                                     "global_range_per_action_dim", "clip_candidates"}


def test_a_users_algorithm_trains_on_a_probe_and_differs_from_zospi():
    # probe_quadratic: one step, reward 1 - (a - 0.5)^2; the untrained actor scores 0.52 at 1000
    # steps (before any update); seed 0 reaches 1.000 at 2000 steps and stays (zospi: 0.997).
    mine = train(Config.from_dict(dict(algo="top_k_zospi", algo_kwargs={"k": 4}, **PROBE)), progress=False)
    zospi = train(Config.from_dict(dict(algo="zospi", **PROBE)), progress=False)
    returns = np.asarray(mine.metrics["eval_return"])
    assert np.all(np.isfinite(returns)) and returns[0] < 0.6 and returns[-1] > 0.98
    # Same seed, same draws up to the actor step: a different policy-improvement rule shows.
    assert not np.allclose(np.asarray(mine.state.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"]),
                           np.asarray(zospi.state.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"]))


def test_a_users_algorithm_runs_as_a_population():
    from zospi_jax.run.population import train_population

    (result,) = train_population(Config.from_dict(dict(algo="top_k_zospi", **{**PROBE, "total_steps": 2000})), seeds=range(2))
    returns = np.asarray(result.metrics["eval_return"])
    assert returns.shape == (2, 2) and not np.allclose(returns[0], returns[1])


def test_the_design_page_shows_this_code():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "design.md").read_text()
    block = page.split("A whole example, from `tests/test_plugin.py`", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    here = Path(__file__).read_text()
    missing = [line for line in block.splitlines() if line.strip() and line.rstrip() not in here]
    assert not missing, f"docs/design.md's example differs from tests/test_plugin.py: {missing[:3]}"
