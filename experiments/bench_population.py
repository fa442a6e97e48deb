"""Agent-steps/s of maze training against population size, on whatever device JAX finds.

Each size P trains P seeds of the same maze config as ONE compiled call (the path of
``population.train_group``, sharded over every local device). Compilation is timed apart
from the run; the run is timed to ``block_until_ready``. agent-steps/s = P * total_steps /
run seconds; the ratio column is that over population 1's. One run per size.

    python -m experiments.bench_population                              # sizes 1 4 16 64
    python -m experiments.bench_population --sizes 1 2 --total-steps 800 --out /tmp/b.json

Prints a table last and writes the figures, the config, the device and the library
versions to JSON (default ``experiments/results/bench_population.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

from zospi_jax.config import Config
from zospi_jax.population import estimate_memory, prepare_group
from zospi_jax.runner import versions

BENCH = dict(total_steps=4000, eval_every=2000, start_steps=1000, eval_episodes=16)
"""The maze defaults (N=32, 8 envs, batch 128, 101 candidates, 64-64 networks), shortened so that
population 64 runs in minutes on a CPU; a quarter of the steps is warm-up."""


def bench(config: Config, sizes: list[int]) -> list[dict]:
    rows = []
    for size in sizes:
        configs = [config.replace(seed=s) for s in range(size)]
        estimate = estimate_memory(config, size)
        if not estimate.fits:
            rows.append({"population": size, "skipped": estimate.describe()})
            continue
        call = prepare_group(configs)
        start = time.perf_counter()
        compiled = call.fn.lower(*call.args).compile()
        compile_s = time.perf_counter() - start
        start = time.perf_counter()
        jax.block_until_ready(compiled(*call.args))
        run_s = time.perf_counter() - start
        rows.append({"population": size, "devices": len(call.devices), "compile_s": round(compile_s, 3),
                     "run_s": round(run_s, 3), "agent_steps_per_s": size * config.total_steps / run_s})
    base = next((r["agent_steps_per_s"] for r in rows if r["population"] == 1 and "run_s" in r), None)
    for r in rows:
        if base and "run_s" in r:
            r["ratio_to_population_1"] = r["agent_steps_per_s"] / base
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64])
    parser.add_argument("--total-steps", type=int, default=BENCH["total_steps"])
    parser.add_argument("--small", action="store_true", help="tiny networks and maze (for the test)")
    parser.add_argument("--out", default="experiments/results/bench_population.json")
    args = parser.parse_args(argv)
    settings = {**BENCH, "total_steps": args.total_steps}
    if args.small:
        settings.update(eval_every=400, start_steps=400, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32,
                        n_local=4, n_global=4, actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1)
    config = Config(**settings)
    rows = bench(config, args.sizes)
    device = jax.devices()[0]
    report = {"device": f"{device.platform} {device.device_kind}", "local_devices": jax.local_device_count(),
              "matmul_precision": str(jax.config.jax_default_matmul_precision or "default"),
              "config": config.to_dict(), "versions": versions(), "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"maze training, {config.total_steps} steps per agent, on {report['device']} "
          f"x{report['local_devices']}; JSON: {out}")
    print(f"{'population':>10} {'compile s':>10} {'run s':>9} {'agent-steps/s':>14} {'ratio':>7}")
    for r in rows:
        if "skipped" in r:
            print(f"{r['population']:>10} skipped: {r['skipped']}")
        else:
            print(f"{r['population']:>10} {r['compile_s']:>10.1f} {r['run_s']:>9.2f} {r['agent_steps_per_s']:>14.0f} "
                  f"{r.get('ratio_to_population_1', float('nan')):>7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
