"""Each algorithm's diagnostics on fixed batches whose answer is known, and their way into
metrics.csv, TensorBoard and population rows."""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zospi_jax import Config, train
from zospi_jax.algos import LearnerView, Networks, get_algorithm
from zospi_jax.core.networks import Actor, Critic, init_critics

OBS, ACT, B = 3, 2, 64


def _config(**values):
    """A Config from values shared by several algorithms: each drops the others' settings."""
    return Config.from_dict(values, drop_foreign=True)


def _linear_critics(action_weight: float, k: int = 2, spread: float = 0.0):
    """Q_k(s, a) = action_weight * sum(a) (+ k * spread * sum(a)): a critic with no hidden layer."""
    critic = Critic(())
    params = init_critics(critic, jax.random.PRNGKey(0), k, jnp.zeros(OBS), jnp.zeros(ACT))
    kernel = jnp.zeros((k, OBS + ACT, 1))
    kernel = kernel.at[:, OBS:, 0].set((action_weight + spread * jnp.arange(k))[:, None])
    params = {"params": {"MLP_0": {"Dense_0": {"kernel": kernel, "bias": jnp.zeros((k, 1))}}}}
    return critic, params


def _zospi_aux(algo, critic, critics, **changes):
    ensemble = {"ensemble_size": critics["params"]["MLP_0"]["Dense_0"]["kernel"].shape[0]} if algo == "zospi_ucb" else {}
    config = Config.from_dict(dict(algo=algo, **ensemble, **changes, algo_kwargs=dict(n_local=20, n_global=20, local_std=0.01)))
    actor = Actor((8,), ACT)
    nets = Networks(actor, critic, -1.0, 1.0)
    params = actor.init(jax.random.PRNGKey(1), jnp.zeros(OBS))
    params = jax.tree.map(lambda p: p * 0.01, params)  # pi(s) close to 0
    obs = jax.random.normal(jax.random.PRNGKey(2), (B, OBS))
    view = LearnerView(params, params, critics, critics, None)
    _, aux = get_algorithm(algo).make_actor_loss(nets, config)(params, view, obs, jax.random.PRNGKey(3),
                                                               config.hyperparams())
    return {k: float(v) for k, v in aux.items()}, actor.apply(params, obs)


def test_a_critic_rising_towards_a_corner_makes_a_global_sample_win():
    # Q = 5 (a_1 + a_2): the best of 20 uniform samples over the box is far up its diagonal, while the
    # local samples stay within about 0.03 of pi(s) ~ 0: the global samples win every state.
    critic, critics = _linear_critics(5.0)
    aux, current = _zospi_aux("zospi", critic, critics)
    assert aux["zo_from_global"] == 1.0 and aux["zo_from_centre"] == aux["zo_from_local"] == 0.0
    assert aux["zo_improved"] == 1.0 and aux["zo_from_refined"] == 0.0
    assert aux["zo_gain"] > 5.0  # the best of 20 uniform sums is above 1 in every state, times 5
    assert 0.8 < aux["zo_distance"] < 2 ** 1.5
    assert aux["zo_regression_error"] == pytest.approx(aux["zo_regression_error"])
    assert aux["zo_regression_error"] > aux["zo_distance"] ** 2 * 0.5


def test_a_critic_blind_to_the_action_keeps_the_centre():
    # Every candidate ties with pi(s): argmax keeps candidate 0, nothing improves, a+ = pi(s).
    critic, critics = _linear_critics(0.0)
    aux, _ = _zospi_aux("zospi", critic, critics)
    assert aux["zo_from_centre"] == 1.0 and aux["zo_improved"] == 0.0
    assert aux["zo_gain"] == 0.0 and aux["zo_distance"] == 0.0 and aux["zo_regression_error"] == 0.0


def test_refined_points_are_counted_as_refined():
    critic, critics = _linear_critics(5.0)
    aux, _ = _zospi_aux("zospi", critic, critics, zo_search="refine", refine_steps=2, n_refine=4)
    assert aux["zo_from_refined"] == 1.0 and aux["zo_from_global"] == 0.0


def test_ucb_reports_the_ensemble_spread_at_the_winner_and_the_bonus_share():
    critic, same = _linear_critics(5.0, k=3)
    aux, _ = _zospi_aux("zospi_ucb", critic, same)
    assert aux["ucb_std"] == pytest.approx(0.0, abs=1e-6) and aux["ucb_bonus_share"] == pytest.approx(0.0, abs=1e-6)
    critic, spread = _linear_critics(5.0, k=3, spread=1.0)  # Q_k = (5 + k) sum(a): std_k = sqrt(2/3) |sum(a)|
    aux, _ = _zospi_aux("zospi_ucb", critic, spread)
    assert aux["ucb_std"] > 0.5
    # phi = 1: share = sqrt(2/3) / (6 + sqrt(2/3)) wherever sum(a+) > 0 (all states here)
    assert aux["ucb_bonus_share"] == pytest.approx(np.sqrt(2 / 3) / (6 + np.sqrt(2 / 3)), rel=1e-3)


def test_td3_reports_its_actor_q_and_the_twin_gap():
    critic, critics = _linear_critics(2.0, k=2, spread=1.0)  # Q_1 = 2 sum(a), Q_2 = 3 sum(a)
    config = Config(algo="td3")
    actor = Actor((8,), ACT)
    nets = Networks(actor, critic, -1.0, 1.0)
    params = actor.init(jax.random.PRNGKey(1), jnp.zeros(OBS))
    obs = jax.random.normal(jax.random.PRNGKey(2), (B, OBS))
    _, aux = get_algorithm("td3").make_actor_loss(nets, config)(params, LearnerView(params, params, critics, critics,
                                                                                      None), obs, None, None)
    total = jnp.sum(actor.apply(params, obs), axis=-1)
    assert float(aux["actor_q"]) == pytest.approx(float(jnp.mean(2 * total)), rel=1e-5)
    assert float(aux["q_gap"]) == pytest.approx(float(jnp.mean(jnp.abs(total))), rel=1e-5)
    assert get_algorithm("ddpg").diagnostics == ("actor_q",)


SMALL = dict(total_steps=1200, eval_every=400, start_steps=400, num_envs=4, batch_size=16, eval_episodes=2,
             env_kwargs={"size": 8}, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2)


@pytest.mark.parametrize("algo", ["zospi", "td3", "sac"])
def test_diagnostics_reach_metrics_csv_and_tensorboard(tmp_path, algo):
    from tbparse import SummaryReader

    result = train(_config(algo=algo, **SMALL), run_dir=tmp_path / "run", progress=False)
    names = get_algorithm(algo).diagnostics
    with (tmp_path / "run" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0])
    assert header[header.index("q_mean") + 1:header.index("wall_time")] == list(names)
    # Warm-up ends at 400 steps: the first chunk has no actor step (nan), the later ones do.
    assert np.isnan(float(rows[0][names[0]])) and all(np.isfinite(float(r[n])) for r in rows[1:] for n in names)
    np.testing.assert_allclose(result.metrics[names[-1]], [float(r[names[-1]]) for r in rows], rtol=1e-6)
    tags = set(SummaryReader(str(tmp_path / "run")).scalars["tag"])
    assert {f"diagnostics/{n}" for n in names} <= tags
    if algo == "sac":
        alpha = [float(r["alpha"]) for r in rows[1:]]
        assert all(0 < a < 1.0 for a in alpha) and alpha[-1] < alpha[0]  # tuned down from 1
        assert np.exp(float(result.state.extra["log_alpha"])) == pytest.approx(alpha[-1], rel=0.2)


def test_population_rows_carry_each_members_diagnostics_and_the_switch_removes_them():
    from zospi_jax.run.population import train_population

    (result,) = train_population(Config.from_dict(SMALL), seeds=range(2))
    assert result.metrics["zo_improved"].shape == (2, 3)
    assert not np.allclose(result.metrics["zo_gain"][:, 1:][0], result.metrics["zo_gain"][:, 1:][1])
    off = train(Config.from_dict(dict(diagnostics=False, **SMALL)), progress=False)
    assert "zo_improved" not in off.metrics and "eval_return" in off.metrics


def test_compare_draws_any_metrics_column_and_lists_them_for_an_unknown_name(tmp_path):
    from zospi_jax.cli import main

    train(Config.from_dict(SMALL), run_dir=tmp_path / "a", progress=False)
    train(Config.from_dict(dict(seed=1, **SMALL)), run_dir=tmp_path / "b", progress=False)
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--metric", "zo_from_global",
                 "--out", str(tmp_path / "zo.png")]) == 0
    text = (tmp_path / "zo.md").read_text()
    assert "final zo_from_global" in text and (tmp_path / "zo.png").stat().st_size > 0
    finals = [float(list(csv.DictReader((tmp_path / r / "metrics.csv").open()))[-1]["zo_from_global"]) for r in "ab"]
    assert f"{np.mean(finals):.2f} +- {np.std(finals):.2f}" in text
    from zospi_jax.analysis.compare import CompareError, compare

    with pytest.raises(CompareError, match="has no column 'nope'; its columns: eval_return, .*zo_improved"):
        compare([tmp_path / "a"], tmp_path / "x.png", "nope")
