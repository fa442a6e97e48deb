"""How long XLA's CPU backend takes to compile a training chunk under the test suite's flags and without
them, each setting in a fresh process, side by side.

    python -m experiments.compile_time [--cases maze hopper] [--out docs/data/compile]

For each case (``maze``: the fault soak's chunk, tests/test_faults.py's ``SMALL``; ``hopper``: the
locomotion script's smallest MJX chunk) and each of ``FLAGS``, one fresh process traces and lowers
the chunk once, then compiles it and the initial state once, with no compilation cache. Writes
``compile.json`` (seconds per case and setting, with provenance and the machine) into ``--out`` and
prints the table of docs/results/runtime.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from experiments.common import fresh_python, markdown_table, write_record

FLAGS = {
    "-O0": "--xla_backend_optimization_level=0",
    "-O0, no fusion emitters (the suite's)": "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false",
}
"""The XLA_FLAGS compared: LLVM -O0 alone, and with XLA's older LLVM IR emitters for fusions."""
CASES = ("maze", "hopper")

_CHILD = """
import json, sys, time
import jax
from zospi_jax import Config
from zospi_jax.trainer import make_trainer
if sys.argv[1] == "maze":
    sys.path.insert(0, "tests")
    from test_faults import SMALL
    config = Config.from_dict(SMALL)
else:
    import argparse
    from experiments import locomotion
    args = argparse.Namespace(smoke=True, num_envs=0, updates_per_step=0, preset=None, algo_kwargs=(), steps=32,
                              eval_every=16)
    config = locomotion.config_for("hopper", "zospi", args)
trainer, hp = make_trainer(config), config.hyperparams()
state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), hp)
start = time.perf_counter(); lowered = jax.jit(trainer.train_chunk).lower(state, hp); lower = time.perf_counter() - start
start = time.perf_counter(); lowered.compile(); chunk = time.perf_counter() - start
start = time.perf_counter(); jax.jit(trainer.init).lower(jax.random.PRNGKey(0), hp).compile(); init = time.perf_counter() - start
print(json.dumps({"trace_and_lower_s": round(lower, 2), "chunk_compile_s": round(chunk, 2), "init_compile_s": round(init, 2)}))
"""


def measure(case: str, flags: str) -> dict:
    """One fresh process's seconds for ``case`` under ``flags`` (no compilation cache)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(XLA_FLAGS=flags, JAX_PLATFORMS=env.get("JAX_PLATFORMS", "cpu"))
    done = fresh_python(f"compile_time: {case} with {flags!r}", _CHILD, case, cwd=Path(__file__).resolve().parents[1],
                        env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


def table(record: dict) -> str:
    """docs/results/runtime.md's compile table, from a ``compile.json``."""
    rows = []
    for case, by_setting in record["results"].items():
        base = by_setting[next(iter(FLAGS))]
        for setting, r in by_setting.items():
            rows.append([case, setting, f"{r['chunk_compile_s']:.1f}", f"{r['init_compile_s']:.1f}",
                         f"{base['chunk_compile_s'] / r['chunk_compile_s']:.2f}x"])
    return markdown_table(["chunk", "XLA flags", "chunk compile s", "initial state compile s",
                           "chunk speed-up over -O0"], rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.compile_time", description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    parser.add_argument("--out", type=Path, default=Path("docs/data/compile"), help="folder of compile.json")
    args = parser.parse_args(argv)
    results = {case: {setting: measure(case, flags) for setting, flags in FLAGS.items()} for case in args.cases}
    record = write_record(args.out / "compile.json", {"flags": FLAGS, "results": results})
    print(table(record), end="")
    print(f"(one fresh process per row, no compilation cache; wrote {args.out / 'compile.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
