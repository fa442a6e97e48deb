"""Populations: one compiled call per static group, members equal to single runs, sharding,
memory refusal, and population of one being the plain jitted run."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.run import driver
from zospi_jax.config import ConfigError
from zospi_jax.run.population import (
    STATIC_FIELDS, TRACED_FIELDS, PopulationMemoryError, device_capacity, estimate_memory, expand_members,
    group_members, static_key, train_group, train_population,
)
from zospi_jax.trainer import make_train, make_trainer

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(total_steps=1200, eval_every=400, start_steps=400, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32,
             n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_every_member_equals_its_single_run():
    config = Config.from_dict(SMALL)
    (group,) = train_population(config, seeds=[0, 1], sweep={"local_std": [0.1, 0.5]})
    assert [(c.seed, c.algo_settings.local_std) for c in group.configs] == [(0, 0.1), (1, 0.1), (0, 0.5), (1, 0.5)]
    assert group.metrics["eval_return"].shape == (4, config.num_chunks)
    # jit(make_train) is the plain runner's run (test_learning checks it against runner.train);
    # one compile serves every member, as seeds and local_std are traced inputs.
    single = jax.jit(make_train(config))
    for j, member in enumerate(group.configs):
        state, metrics = single(jax.random.PRNGKey(member.seed), member.hyperparams())
        np.testing.assert_allclose(group.metrics["eval_return"][j], np.asarray(metrics.eval_return),
                                   rtol=1e-5, atol=1e-4)
        for a, b in zip(_leaves(group.state.actor_params), _leaves(state.actor_params)):
            np.testing.assert_allclose(a[j], b, rtol=1e-5, atol=1e-5)


def test_a_population_of_one_is_the_plain_jitted_run():
    config = Config.from_dict(dict(**SMALL, seed=5))
    program = driver.prepare([config])
    np.testing.assert_array_equal(np.asarray(program.keys), np.asarray(jax.random.PRNGKey(5)))
    state = program.init(program.keys, program.hp)
    trainer = make_trainer(config)
    plain = jax.jit(trainer.train_chunk, donate_argnums=0).lower(state, program.hp)
    # The same program, not a batch of one: no vmap, so no cond turned into a select.
    assert program.chunk.lower(state, program.hp).as_text() == plain.as_text()
    assert len(program.devices) == 1 and not program.population


def test_members_are_grouped_by_static_fields():
    assert "seed" not in STATIC_FIELDS and not set(STATIC_FIELDS) & set(TRACED_FIELDS)
    assert {"batch_size", "num_envs", "actor_hidden", "algo", "env", "algo_kwargs"} <= set(STATIC_FIELDS)
    # The algorithm's static settings are part of the key, its traced ones (local_std) are not.
    key = dict(static_key(Config.from_dict(SMALL)))
    assert key["n_local"] == SMALL["n_local"] and key["local_dist"] == "gaussian" and "local_std" not in key
    members = expand_members(Config.from_dict(SMALL), seeds=[0, 1],
                             sweep={"local_std": [0.1, 0.3], "n_local": [4, 8], "actor_lr": [1e-3, 3e-4]})
    assert len(members) == 16
    groups = group_members(members)
    assert [len(g) for g in groups] == [8, 8]
    for g in groups:
        assert len({members[i].algo_settings.n_local for i in g}) == 1
        assert len({(members[i].seed, members[i].algo_settings.local_std, members[i].actor_lr) for i in g}) == 8
    with pytest.raises(ConfigError, match="differ in n_local"):
        train_group([members[groups[0][0]], members[groups[1][0]]])
    with pytest.raises(ConfigError, match="seeds"):
        expand_members(Config.from_dict(SMALL), sweep={"seed": [1, 2]})


def test_memory_estimate_counts_the_replay_and_refuses_an_impossible_population():
    config = Config.from_dict({**SMALL, "buffer_size": 1_000_000})
    estimate = estimate_memory(config, 4)
    # A maze transition is obs 2 + action 2 + reward + next_obs 2 + terminated = 8 float32.
    assert 1_000_000 * 8 * 4 <= estimate.replay_bytes <= 1.01 * 1_000_000 * 8 * 4
    assert estimate.state_bytes > estimate.replay_bytes and estimate.fits
    capacity, source, shared = device_capacity(jax.devices()[0])
    assert shared and capacity == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    huge = Config.from_dict({**SMALL, "buffer_size": 500_000_000})
    members = [huge.replace(seed=s) for s in range(64)]
    assert not estimate_memory(huge, 64).fits
    with pytest.raises(PopulationMemoryError, match=r"64 member\(s\).*GiB.*the host .* has .*GiB"):
        train_group(members)


SHARDED = """
import dataclasses, json, jax, numpy as np
from jax.sharding import PartitionSpec
from zospi_jax import Config
from zospi_jax.run import driver
from zospi_jax.run.driver import POPULATION_AXIS
from zospi_jax.trainer import make_train
config = Config.from_dict({small})
assert jax.local_device_count() == 4
members = [config.replace(seed=s).with_settings(local_std=v) for v in (0.1, 0.5) for s in (0, 1, 2)]
program = driver.prepare(members)         # what train_group runs: 6 members padded to 8 on 4 devices
padded_state = program.init(program.keys, program.hp)
leaf = jax.tree.leaves(padded_state.actor_params)[0]
metrics = type("M", (), dict(eval_return=driver.run(members, progress=False).metrics["eval_return"]))
single = jax.jit(make_train(config))      # the unsharded reference: each member alone on device 0
ref = [np.asarray(single(jax.random.PRNGKey(c.seed), c.hyperparams())[1].eval_return) for c in members]
print(json.dumps({{
    "shape": list(metrics.eval_return.shape), "padded": leaf.shape[0],
    "max_diff": float(np.max(np.abs(np.asarray(metrics.eval_return) - np.stack(ref)))),
    "spec_ok": leaf.sharding.spec == PartitionSpec(POPULATION_AXIS), "devices": len(leaf.sharding.device_set),
    "shard_rows": sorted({{s.data.shape[0] for s in leaf.addressable_shards}}),
}}))
"""


@pytest.mark.slow
def test_sharded_population_on_four_cpu_devices_equals_unsharded(tmp_path):
    script = SHARDED.format(small=repr(SMALL))
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4",
           "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["shape"] == [6, 3] and out["padded"] == 8
    assert out["spec_ok"] and out["devices"] == 4 and out["shard_rows"] == [2]
    assert out["max_diff"] < 1e-3


def test_sweep_file_errors_name_the_problem(tmp_path):
    from zospi_jax.run.sweep import load_sweep

    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {env_kwargs: {size: 8}}\ngrid: {local_std: 0.3}\n")
    with pytest.raises(ConfigError, match="grid must map field names to non-empty lists"):
        load_sweep(bad)
    bad.write_text("base: {env_kwargs: {size: 8}}\nvariants: [{label: a, nonsense: 1}]\n")
    with pytest.raises(ConfigError, match="nonsense"):
        load_sweep(bad)
    bad.write_text("bases: {}\n")
    with pytest.raises(ConfigError, match="unknown key.*bases"):
        load_sweep(bad)
    proc = subprocess.run([sys.executable, "-m", "zospi_jax.cli", "sweep", str(bad)], capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("zospi: error: sweep file: unknown key")
    bad.write_text("base: {env: gymnax/Pendulum}\n")
    with pytest.raises(ConfigError, match="did you mean gymnax/Pendulum-v1"):
        load_sweep(bad)
    bad.write_text("base: {env_kwargs: {size: 8}}\ngrid: {env_kwargs: [{size: 8}, {sise: 4}]}\n")
    with pytest.raises(ConfigError, match="takes no setting 'sise'"):
        load_sweep(bad)


def test_fig3_sweep_files_group_into_one_call_per_static_setting():
    from zospi_jax.run.sweep import load_sweep, plan_calls

    sweep = load_sweep(ROOT / "experiments/sweeps/fig3_local_range_maze.yaml")
    calls = plan_calls(sweep, list(range(len(sweep.members))))
    labels = [sorted({sweep.members[i].label for i in call}) for call in calls]
    assert labels == [["N(0.1)", "N(0.3)", "N(0.5)"], ["U(0.5)"], ["ZOSPI local+global"], ["TD3"]]
    assert all(sweep.members[i].config.algo_settings.n_global == 0 for i in calls[0] + calls[1])
    assert {sweep.members[i].config.algo_settings.local_std for i in calls[0]} == {0.1, 0.3, 0.5}
    walker = load_sweep(ROOT / "experiments/sweeps/fig3_local_range_walker2d.yaml")
    assert len(plan_calls(walker, list(range(len(walker.members))))) == 4
    assert {m.config.env for m in walker.members} == {"walker2d"}
