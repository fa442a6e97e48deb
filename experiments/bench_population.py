"""Agent-steps/s of maze training against population size, on whatever device JAX finds.

Each size P times P seeds of the same maze config as ONE vmapped population with
``zospi_jax.run.bench.measure_algo`` (what ``zospi bench --population P`` reports): the compile of the
training chunk, and the training step (collect, then learn) as a compiled scan, the fastest of two
calls after a warm-up. agent-steps/s = P * num_envs / step seconds; ``run_s`` is what
``total_steps`` env steps per agent take at that rate (training only: evaluation and the run
driver's per-chunk work are not in it); the ratio column is agent-steps/s over population 1's.

    python -m experiments.bench_population                              # sizes 1 4 16 64
    python -m experiments.bench_population --sizes 1 2 --total-steps 800 --out /tmp/b.json

Prints a table last and writes the figures, the config, the device and the library
versions to JSON (default ``experiments/results/bench_population.json``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import tyro

from experiments.common import ScriptError, exit_on_script_error, report_head, require_positive, write_json
from zospi_jax.run.bench import measure_algo
from zospi_jax.config import Config, ConfigError
from zospi_jax.run.population import estimate_memory

PROG = "experiments.bench_population"

BENCH = dict(total_steps=4000, eval_every=2000, start_steps=1000, eval_episodes=16)
"""The maze defaults (N=32, 8 envs, batch 128, 101 candidates, 64-64 networks), shortened so that
population 64 runs in minutes on a CPU; a quarter of the steps is warm-up."""
SMALL = dict(eval_every=400, start_steps=400, eval_episodes=4, env_kwargs={"size": 8}, batch_size=32, n_local=4, n_global=4,
             actor_hidden=(16,), critic_hidden=(16,), updates_per_step=1)
"""--small: an 8x8 maze and tiny networks (tests)."""


def bench(config: Config, sizes: list[int], iterations: int = 20) -> list[dict]:
    rows = []
    for size in sizes:
        estimate = estimate_memory(config, size)
        if not estimate.fits:
            rows.append({"population": size, "skipped": estimate.describe()})
            continue
        cost = measure_algo(config, population=size, iterations=iterations)
        run_s = config.total_steps / config.num_envs * cost.seconds["step"]
        rows.append({"population": size, "devices": 1, "compile_s": round(cost.compile_s, 3), "run_s": round(run_s, 3),
                     "agent_steps_per_s": cost.env_steps_per_s, "step_ms": 1e3 * cost.seconds["step"],
                     "memory_bytes": cost.memory_bytes, "memory_source": cost.memory_source})
    base = next((r["agent_steps_per_s"] for r in rows if r["population"] == 1 and "run_s" in r), None)
    for r in rows:
        if base and "run_s" in r:
            r["ratio_to_population_1"] = r["agent_steps_per_s"] / base
    return rows


@dataclass(frozen=True)
class Args:
    """The population benchmark's settings (every field a flag: --sizes, --total-steps ...)."""

    sizes: tuple[int, ...] = (1, 4, 16, 64)
    """Population sizes, each trained as one compiled population."""
    total_steps: int = BENCH["total_steps"]
    """Env steps per agent."""
    small: bool = False
    """Tiny networks and maze (tests)."""
    out: Path = Path("experiments/results/bench_population.json")
    """The JSON report."""


def config_for(args: Args) -> Config:
    """The benchmark's maze config at ``args``' budget; ``ScriptError`` if Config refuses it."""
    settings = {**BENCH, **(SMALL if args.small else {}), "total_steps": args.total_steps}
    try:
        return Config.from_dict(settings, drop_foreign=True)
    except ConfigError as err:
        raise ScriptError(f"--total-steps {args.total_steps}: {err}") from None


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, prog=PROG, description=__doc__)
    with exit_on_script_error(PROG):
        require_positive(args, "sizes", "total_steps")
        config = config_for(args)
    rows = bench(config, list(args.sizes))
    device = jax.devices()[0]
    report = {**report_head(args), "device": f"{device.platform} {device.device_kind}",
              "local_devices": jax.local_device_count(),
              "matmul_precision": str(jax.config.jax_default_matmul_precision or "default"),
              "config": config.to_dict(), "rows": rows}
    write_json(args.out, report)
    print(f"maze training, {config.total_steps} steps per agent, on {report['device']} "
          f"x{report['local_devices']}; JSON: {args.out}")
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
