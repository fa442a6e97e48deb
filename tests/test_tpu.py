"""The training chunk compiles for a TPU chip on this CPU (libtpu's compile-only topologies), fits
its HBM, and XLA's estimates of it are finite and positive: the default job and the MJX hopper
chunk, with ZOSPI and ZOSPI-UCB; a population sharded over an 8-chip slice needs no collective.
Skipped, with the reason printed (``-ra``), where libtpu is not installed; the error paths are
checked everywhere."""

import importlib.util
import math
import re

import jax
import jax.numpy as jnp
import pytest

from zospi_jax import Config, bench
from zospi_jax.cli import main
from zospi_jax.run import tpu

HAVE_LIBTPU = importlib.util.find_spec("libtpu") is not None
_skip = pytest.mark.skipif(not HAVE_LIBTPU, reason=f"libtpu is not installed here ({tpu.INSTALL}): "
                                                   "nothing is compiled for a TPU")


def needs_libtpu(test):
    """Compiles for a TPU: skipped without libtpu, and in the slow tier (each compile takes tens of
    seconds on 2 cores)."""
    return pytest.mark.slow(_skip(test))
TINY = dict(total_steps=16, eval_every=8, num_envs=2, batch_size=4, buffer_size=64, start_steps=4, eval_episodes=1,
            actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2, ensemble_size=2, updates_per_step=1)
HOPPER = dict(TINY, env="hopper", backend="mjx", episode_length=4, mjx_solver="cg", mjx_jacobian="sparse",
              mjx_iterations=4, mjx_ls_iterations=4)


def test_unknown_topology_is_one_line_listing_the_known_ones(capsys):
    assert main(["bench", "--tpu", "v9x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("zospi: error: --tpu: unknown TPU 'v9x'")
    assert all(g in err for g in tpu.GENERATIONS) and "v5e:2x4" in err
    assert main(["bench", "--tpu", "v5e:2x2x2"]) == 2  # v5e slices have two dimensions
    assert "2 dimensions" in capsys.readouterr().err


def test_missing_libtpu_names_the_install_line(monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "libtpu" else real(name, *a))
    assert main(["bench", "--tpu", "v5e", "--against", "td3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs libtpu" in err and tpu.INSTALL in err


@needs_libtpu
def test_a_negative_or_missing_cost_model_time_is_no_estimate_and_prints_n_a():
    """The TPU cost model answers a negative optimal_seconds for programs with custom calls it
    cannot cost (the hopper locomotion preset's collect, MJX's Newton solver: -8.37 s): no rate may
    be derived from it."""
    assert tpu.usable_estimate(1.5e-4) == 1.5e-4
    for bad in (-8.37, 0.0, None, float("inf"), float("nan"), "x"):
        assert math.isnan(tpu.usable_estimate(bad)), bad
    assert tpu._est(float("nan"), "9.4f") == "      n/a" and tpu._est(0.25, "9.4f") == "   0.2500"
    assert tpu.none_for_nan({"a": [float("nan"), 1.0], "b": float("nan")}) == {"a": [None, 1.0], "b": None}


def test_cost_analysis_counts_a_loop_body_once():
    """Why every part is estimated from a program of one iteration: a scan of 10 matmuls is
    charged the flops of one."""
    chip = jax.sharding.SingleDeviceSharding(tpu.resolve("v5e").chip)
    x = jax.ShapeDtypeStruct((512, 512), jnp.float32, sharding=chip)

    def scan(n):
        return jax.jit(lambda a: jax.lax.scan(lambda c, _: (jnp.tanh(c @ a), None), a, None, length=n)[0])

    one, ten = tpu.compile_for(scan(1), x), tpu.compile_for(scan(10), x)
    assert one.flops >= 2 * 512**3 and ten.flops < 1.01 * one.flops  # not 10x: the loop's counter aside, the same


def _finite_positive(x: float) -> bool:
    return math.isfinite(x) and x > 0


@needs_libtpu
def test_default_job_compiles_for_v5e_and_fits():
    """``zospi_jax.bench(Config(), tpu="v5e")``: the default job's chunk and its one-iteration parts."""
    report = bench(Config(), tpu="v5e")
    (row,) = report.rows
    assert row.fits and row.largest_population_per_chip >= 1
    assert set(row.parts) == {"step", "collect", "learn", "update", "scoring"}
    assert all(_finite_positive(p.estimated_s) and _finite_positive(p.bytes_accessed) for p in row.parts.values())
    assert row.parts["learn"].estimated_s == pytest.approx(Config().updates_per_step * row.parts["update"].estimated_s)
    assert not row.chunk.collectives
    assert "ESTIMATE" in report.table() and "estimates" in report.to_dict()["kind"]


@needs_libtpu
def test_ucb_chunk_on_the_maze_compiles_for_v5e_and_fits():
    """ZOSPI-UCB's chunk (ZOSPI's own is the default job's, above): the same zeroth-order search,
    over an ensemble, with a bootstrap mask per transition."""
    target = tpu.resolve("v5e")
    chunk = tpu.compile_chunk([Config(algo="zospi_ucb")], target)
    assert 0 < chunk.peak_bytes <= target.hbm_bytes
    assert _finite_positive(chunk.estimated_s) and _finite_positive(chunk.flops)


@needs_libtpu
def test_mjx_hopper_chunk_lowers_with_nothing_tpu_hostile_compiles_for_v5e_and_fits():
    """ZOSPI on MJX hopper with the MJX docs' TPU settings (CG solver, sparse Jacobian): the module
    lowered for the chip holds no host callback, no float64 and no custom call but sharding
    markers, its scan stayed a loop, and it compiles within the chip's HBM. (The maze's chunk is
    lowered for TPU and CUDA by tests/test_export.py, also where libtpu is missing.)"""
    from zospi_jax.run import driver

    target = tpu.resolve("v5e")
    config = Config.from_dict(dict(**HOPPER, algo="zospi"), drop_foreign=True)  # TINY serves ZOSPI-UCB too
    program = driver.prepare([config], devices=target.devices, abstract=True)
    state = tpu._abstract(program.abstract_state(), program.state_sharding)
    module = program.chunk.lower(state, program.hp).as_text()
    targets = set(re.findall(r'call_target_name = "([^"]+)"', module))
    assert not targets - {"Sharding", "SPMDFullToShardShape", "SPMDShardToFullShape"}, targets
    assert "f64" not in module and "stablehlo.while" in module
    chunk = tpu.compile_for(program.chunk, state, program.hp)  # the trace above is reused
    assert 0 < chunk.peak_bytes <= target.hbm_bytes
    assert _finite_positive(chunk.estimated_s) and _finite_positive(chunk.flops)


@needs_libtpu
def test_population_shards_over_an_8_chip_slice_without_collectives():
    target = tpu.resolve("v5e:2x4")
    assert len(target.devices) == 8 and target.hosts == 1
    config = Config.from_dict(dict(TINY, env="four_solution_maze", env_kwargs={"size": 4}), drop_foreign=True)
    members = [config.replace(seed=s) for s in range(16)]
    chunk = tpu.compile_chunk(members, target)
    single = tpu.compile_chunk(members[:2], tpu.resolve("v5e"))  # two members on one chip, as each of the eight holds
    assert chunk.argument_bytes == pytest.approx(single.argument_bytes, rel=0.05)
    assert not chunk.collectives, chunk.collectives
