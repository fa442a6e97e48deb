"""The TPU page's data: every figure compiled here for TPU chips with libtpu, none run on one.

    python -m experiments.tpu [--out docs/data/tpu] [--only matmul jobs precision slices layouts tiles widths solver]

Writes one JSON per item into ``--out`` (kept when it exists, so an interrupted run goes on where
it stopped; ``--fresh`` recompiles), each with its provenance (command, versions, libtpu, commit):

* ``matmul.json``: an 8192^3 matmul's estimate in bfloat16 and float32 (default and ``highest``
  precision) against each generation's published peak;
* ``job-<env>-<algo>-<generation>.json``: ``bench_tpu`` of the default job and of the locomotion
  preset on hopper (ZOSPI and TD3), one chip;
* ``precision-<env>-<algo>-<setting>.json``: the one-iteration parts on v5e at ``highest`` and
  with ``score_dtype=bfloat16``;
* ``slice-<topology>.json``: a population of 64 default-job ZOSPI members over a slice, through
  ``driver.prepare``: per-chip memory and the collectives;
* ``layouts-<env>-<algo>.json``: bytes per update with the default argument layouts against the
  loop's (``estimate_parts(loop_layouts=...)``);
* ``tiles-<candidates>.json``: a ZOSPI update of the default job at 101 and 128 candidates;
* ``widths-128-<algo>.json``: the default job's parts at widths 128 (a full lane tile) for 64;
* ``solver-hopper-zospi-<setting>.json``: the locomotion preset's parts with the task's own MJX
  solver and with CG and a sparse Jacobian.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from zospi_jax import Config
from zospi_jax.run import tpu
from zospi_jax.storage.provenance import provenance, tpu_versions

JOBS = {"maze": dict(), "hopper": dict(preset="locomotion", env="hopper")}
GENERATIONS = ("v5e", "v6e", "v4", "v5p")
SLICES = ("v5e:2x4", "v5e:4x4", "v4:2x2x2")


def job_config(name: str, **changes) -> Config:
    spec = dict(JOBS[name])
    preset = spec.pop("preset", None)
    base = Config.from_preset(preset, **spec) if preset else Config.from_dict(spec)
    return base.merged(changes) if changes else base


def write(out: Path, name: str, record: dict) -> None:
    record = {"kind": "XLA TPU compiler estimates (compiled on this machine, not run on a TPU)", **record,
              "provenance": provenance(tpu_compiler=tpu_versions())}
    (out / name).write_text(json.dumps(record, indent=2, default=str))
    print(f"wrote {out / name}", flush=True)


def matmul(out: Path) -> None:
    rows = []
    n = 8192
    for gen in GENERATIONS:
        target = tpu.resolve(gen)
        chip = jax.sharding.SingleDeviceSharding(target.chip)
        for dtype, precision in (("bfloat16", "default"), ("float32", "default"), ("float32", "highest")):
            x = jax.ShapeDtypeStruct((n, n), jnp.dtype(dtype), sharding=chip)
            f = jax.jit(lambda a, b, p=None if precision == "default" else precision: jnp.matmul(a, b, precision=p))
            c = tpu.compile_for(f, x, x)
            peak = target.generation.peak_bf16_tflops / target.generation.devices_per_chip
            rows.append({"generation": gen, "device_kind": target.device_kind, "dtype": dtype, "precision": precision,
                         "n": n, "flops": c.flops, "bytes_accessed": c.bytes_accessed, "estimated_s": c.estimated_s,
                         "estimated_tflops_per_device": c.flops / c.estimated_s / 1e12,
                         "published_peak_bf16_tflops_per_device": peak,
                         "estimate_over_peak": c.flops / c.estimated_s / 1e12 / peak})
    write(out, "matmul.json", {"rows": rows})


def jobs(out: Path, fresh: bool) -> None:
    for gen in GENERATIONS:
        for env in JOBS:
            if env == "hopper" and gen not in ("v5e", "v6e"):
                continue
            for algo in ("zospi", "td3"):
                name = f"job-{env}-{algo}-{gen}.json"
                if (out / name).exists() and not fresh:
                    continue
                report = tpu.bench_tpu(job_config(env, algo=algo), gen, say=print)
                print(report.table(), flush=True)
                write(out, name, report.to_dict())


def precision(out: Path, fresh: bool) -> None:
    target = tpu.resolve("v5e")
    for env in JOBS:
        for algo in ("zospi", "td3"):
            for setting, changes in (("highest", dict(matmul_precision="highest")),
                                     ("score-bf16", dict(score_dtype="bfloat16"))):
                if algo == "td3" and setting == "score-bf16":
                    continue  # TD3 scores no candidates
                name = f"precision-{env}-{algo}-{setting}.json"
                if (out / name).exists() and not fresh:
                    continue
                config = job_config(env, algo=algo, **changes)
                with contextlib.nullcontext() if config.matmul_precision == "default" else \
                        jax.default_matmul_precision(config.matmul_precision):
                    parts, state_bytes = tpu.estimate_parts(config, target)
                write(out, name, {"config": config.to_dict(), "target": target.topology, "setting": setting,
                                  "parts_estimate": {k: dataclasses.asdict(p) for k, p in parts.items()}})


def slices(out: Path, fresh: bool) -> None:
    for topology in SLICES:
        name = f"slice-{topology.replace(':', '-')}.json"
        if (out / name).exists() and not fresh:
            continue
        target = tpu.resolve(topology)
        config = Config()
        members = [config.replace(seed=s) for s in range(64)]
        record = {"topology": topology, "devices": len(target.devices), "hosts": target.hosts,
                  "device_kind": target.device_kind, "population": 64, "config": config.to_dict()}
        try:
            chunk = tpu.compile_chunk(members, target)
            record.update(compiles=True, chunk={**dataclasses.asdict(chunk), "peak_bytes_per_chip": chunk.peak_bytes})
        except Exception as err:  # a multi-host slice from one process: the finding is the message
            record.update(compiles=False, error=f"{type(err).__name__}: {str(err).strip().splitlines()[0]}")
        print(record.get("chunk", record.get("error")), flush=True)
        write(out, name, record)


def layouts(out: Path, fresh: bool) -> None:
    target = tpu.resolve("v5e")
    for env in JOBS:
        for algo in ("zospi", "td3"):
            name = f"layouts-{env}-{algo}.json"
            if (out / name).exists() and not fresh:
                continue
            config = job_config(env, algo=algo)
            record = {"config": config.to_dict(), "target": target.topology}
            for loop in (False, True):
                parts, state_bytes = tpu.estimate_parts(config, target, loop_layouts=loop)
                record["state_bytes"] = state_bytes
                record["loop_layouts" if loop else "default_layouts"] = {
                    k: dataclasses.asdict(p) for k, p in parts.items() if k in ("update", "collect")}
            write(out, name, record)


def tiles(out: Path, fresh: bool) -> None:
    target = tpu.resolve("v5e")
    for n_global in (50, 77):
        candidates = 1 + 50 + n_global
        name = f"tiles-{candidates}.json"
        if (out / name).exists() and not fresh:
            continue
        config = Config(algo_kwargs=dict(n_global=n_global))
        parts, _ = tpu.estimate_parts(config, target)
        write(out, name, {"config": config.to_dict(), "candidates": candidates, "target": target.topology,
                          "parts_estimate": {k: dataclasses.asdict(p) for k, p in parts.items()}})


def widths(out: Path, fresh: bool) -> None:
    """The default job's ZOSPI and TD3 updates at widths 128 (a full lane tile) beside the default 64."""
    target = tpu.resolve("v5e")
    for algo in ("zospi", "td3"):
        name = f"widths-128-{algo}.json"
        if (out / name).exists() and not fresh:
            continue
        config = Config(algo=algo, actor_hidden=(128, 128), critic_hidden=(128, 128))
        parts, state_bytes = tpu.estimate_parts(config, target)
        write(out, name, {"config": config.to_dict(), "target": target.topology, "widths": 128,
                          "state_bytes": state_bytes,
                          "parts_estimate": tpu.none_for_nan({k: dataclasses.asdict(p) for k, p in parts.items()})})


def solver(out: Path, fresh: bool) -> None:
    """The MJX solver settings on the hopper locomotion preset (ZOSPI, v5e): the task's own and the
    CG + sparse-Jacobian ones (the MJX docs' choice on TPU, and tests/test_tpu.py's)."""
    target = tpu.resolve("v5e")
    for setting, changes in (("task-default", {}), ("cg-sparse", dict(mjx_solver="cg", mjx_jacobian="sparse"))):
        name = f"solver-hopper-zospi-{setting}.json"
        if (out / name).exists() and not fresh:
            continue
        config = job_config("hopper", algo="zospi", **changes)
        parts, state_bytes = tpu.estimate_parts(config, target)
        write(out, name, {"config": config.to_dict(), "target": target.topology, "setting": setting,
                          "state_bytes": state_bytes,
                          "parts_estimate": tpu.none_for_nan({k: dataclasses.asdict(p) for k, p in parts.items()})})


ENV_LABELS = {"maze": "default job (maze)", "hopper": "hopper, locomotion preset (MJX)"}
CHIP_ORDER = ("v5e", "v6e", "v4", "v5p")


def _estimate(value):
    """An estimate from a data file (``tpu.usable_estimate``'s rule), or None where there is none:
    files written before that rule hold the cost model's negative answer, later ones null."""
    seconds = tpu.usable_estimate(value)
    return None if math.isnan(seconds) else seconds


def _fmt(value, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def table_rows(out: Path) -> list[str]:
    """The one-chip table of docs/results/tpu.md, one markdown row per ``job-<env>-<algo>-<chip>.json``."""
    rows = []
    for env in JOBS:
        for gen in CHIP_ORDER:
            found = {}
            for algo in ("zospi", "td3"):
                path = out / f"job-{env}-{algo}-{gen}.json"
                if path.exists():
                    found[algo] = json.loads(path.read_text())
            for algo, record in found.items():
                row = record["rows"][0]
                parts, config = row["parts_estimate"], record["config"]
                update, step = _estimate(parts["update"]["estimated_s"]), _estimate(parts["step"]["estimated_s"])
                learn = _estimate(parts["learn"]["estimated_s"])
                ratio_update = ratio_step = None
                if algo == "zospi" and "td3" in found:
                    other = found["td3"]["rows"][0]["parts_estimate"]
                    u2, s2 = _estimate(other["update"]["estimated_s"]), _estimate(other["step"]["estimated_s"])
                    ratio_update = update / u2 if update and u2 else None
                    ratio_step = step / s2 if step and s2 else None
                members = row["members_per_chip"]
                rows.append(
                    f"| {'ZOSPI' if algo == 'zospi' else 'TD3'} | {ENV_LABELS[env]} | {gen} | "
                    f"yes ({row['chunk']['compile_s']:.1f}) | {row['member_bytes'] / 2**20:.1f} MiB | "
                    f"{row['largest_population_per_chip_estimate']} | {_fmt(update and 1e3 * update, '.4f')} | "
                    f"{_fmt(learn and 1e3 * learn, '.4f')} | "
                    f"{_fmt(step and 1e3 * step, '.4f')} | {_fmt(step and config['num_envs'] * members / step, ',.0f')} | "
                    f"{_fmt(step and config['updates_per_step'] * members / step, ',.0f')} | "
                    f"{_fmt(ratio_update, '.2f') if algo == 'zospi' else ''} | {_fmt(ratio_step, '.2f') if algo == 'zospi' else ''} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/data/tpu")
    parser.add_argument("--only", nargs="+",
                        default=["jobs", "matmul", "slices", "layouts", "precision", "tiles", "widths", "solver"])
    parser.add_argument("--fresh", action="store_true")
    parser.add_argument("--table", action="store_true", help="print the page's one-chip table from --out and stop")
    opts = parser.parse_args(argv)
    out = Path(opts.out)
    if opts.table:
        print("\n".join(table_rows(out)))
        return
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for item in opts.only:
        if item == "matmul":
            matmul(out)
        else:
            globals()[item](out, opts.fresh)
        print(f"{item} done at {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
