"""The maze experiment script end to end (every method, smallest setting) and its brax shim."""

import csv
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import maze_experiment as mx
from zospi_jax.run import brax_compat


def test_device_put_replicated_stacks_on_a_new_leading_axis_that_pmap_accepts():
    tree = {"w": jnp.arange(6.0).reshape(2, 3), "step": 7}
    devices = jax.local_devices()[:1]
    out = brax_compat.device_put_replicated(tree, devices)
    assert out["w"].shape == (1, 2, 3) and out["step"].shape == (1,)
    np.testing.assert_array_equal(out["w"][0], tree["w"])
    assert out["w"].sharding.device_set == set(devices)
    doubled = jax.pmap(lambda t: 2 * t["w"] + t["step"])(out)
    np.testing.assert_array_equal(doubled[0], 2 * tree["w"] + 7)
    brax_compat.install()
    brax_compat.install()  # idempotent
    from brax.training import pmap as brax_pmap

    np.testing.assert_array_equal(brax_pmap.bcast_local_devices(tree, 1)["w"][0], tree["w"])


def test_bad_arguments_are_refused_with_the_argument_named():
    with pytest.raises(mx.ArgsError, match="--methods: unknown a2c"):
        mx.check_args(mx.Args(methods=("zospi", "a2c")))
    with pytest.raises(mx.ArgsError, match="must divide --total-steps"):
        mx.check_args(mx.Args(total_steps=300_000, eval_every=7_000))
    with pytest.raises(mx.ArgsError, match="--seeds must be positive"):
        mx.check_args(mx.Args(seeds=0))


def test_matmul_precision_holds_inside_the_call_only(tmp_path, monkeypatch):
    seen = []

    class Stop(Exception):
        pass

    def stop(args):  # the first thing the training does: record the precision and stop there
        seen.append(jax.config.jax_default_matmul_precision)
        raise Stop

    monkeypatch.setattr(mx, "make_maze", stop)
    before = jax.config.jax_default_matmul_precision
    with pytest.raises(Stop):
        mx.main(mx.Args(out=tmp_path / "maze", matmul_precision="highest"))
    assert seen == ["highest"] and jax.config.jax_default_matmul_precision == before != "highest"


@pytest.mark.slow
def test_smallest_setting_runs_every_method_and_writes_every_file(tmp_path):
    # No --compilation-cache: it would repoint this worker's jax config for every later test
    # (the suite's shared cache is set up by conftest.py).
    args = mx.Args(out=tmp_path / "maze", total_steps=1000, eval_every=1000, seeds=2, smoke=True)
    runs = mx.main(args)
    assert set(runs) == set(mx.METHODS)
    for name in ("returns.csv", "learning_curves.png", "policies.png", "table.md", "versions.json"):
        assert (args.out / name).stat().st_size > 0, name
    with (args.out / "returns.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["method"] for r in rows} == set(mx.METHODS)
    for method in mx.METHODS:
        mine = [r for r in rows if r["method"] == method]
        assert {r["seed"] for r in mine} == {"0", "1"}
        # Every method ends at the same step count.
        assert max(int(r["env_steps"]) for r in mine) == 1000, method
        assert all(np.isfinite(float(r["eval_return"])) for r in mine)
    table = (args.out / "table.md").read_text()
    for label in mx.LABELS.values():
        assert f"| {label} | 2 |" in table
    from zospi_jax.storage.policy import read_policy

    for method in mx.PROJECT_METHODS:  # every seed's final policy is saved, one folder per method
        saved = read_policy(args.out / "runs" / method, member=1)
        assert saved.env_steps == 1000 and saved.config.algo == method and saved.observation_size == 2
    for run in runs.values():
        assert run["fractions"].shape == (2,) and np.all((0 <= run["fractions"]) & (run["fractions"] <= 1))
        assert run["values"].shape == (args.grid ** 2,) and np.all(np.isfinite(run["values"]))
    # The report can be rebuilt from the saved runs alone, with or without the figures.
    for name in ("table.md", "returns.csv", "policies.png", "learning_curves.png"):
        (args.out / name).unlink()
    mx.main(dataclasses.replace(args, report_only=True, figures=False))
    assert (args.out / "table.md").read_text() == table and (args.out / "returns.csv").is_file()
    assert not (args.out / "policies.png").exists()
    mx.main(dataclasses.replace(args, report_only=True))
    assert (args.out / "policies.png").is_file() and (args.out / "learning_curves.png").is_file()


def test_first_seed_runs_later_seeds_of_a_method(tmp_path):
    with pytest.raises(mx.ArgsError, match="--first-seed must be >= 0"):
        mx.check_args(mx.Args(first_seed=-1))
    both = mx.Args(out=tmp_path / "both", total_steps=1000, eval_every=1000, seeds=2, smoke=True,
                   methods=("ddpg",), figures=False)
    later = dataclasses.replace(both, out=tmp_path / "later", seeds=1, first_seed=1)
    run_both, run_later = mx.main(both)["ddpg"], mx.main(later)["ddpg"]
    # Seed 1 run on its own is the second member of the two-seed run.
    np.testing.assert_allclose(run_later["returns"][0], run_both["returns"][1], rtol=1e-5, atol=1e-4)
    with (later.out / "returns.csv").open() as f:
        assert {r["seed"] for r in csv.DictReader(f)} == {"1"}
    # The first folder's seed 0 plus the later folder's seed 1 report as two seeds.
    first = dataclasses.replace(both, out=tmp_path / "first", seeds=1)
    mx.main(first)
    merged = mx.main(dataclasses.replace(first, report_only=True, more_seeds=(later.out,)))["ddpg"]
    np.testing.assert_allclose(merged["returns"], run_both["returns"], rtol=1e-5, atol=1e-4)
    assert "| DDPG | 2 |" in (first.out / "table.md").read_text()
    with (first.out / "returns.csv").open() as f:
        assert {r["seed"] for r in csv.DictReader(f)} == {"0", "1"}
    with pytest.raises(mx.ArgsError, match="starts at seed 0"):
        mx.main(dataclasses.replace(first, report_only=True, more_seeds=(first.out,)))
