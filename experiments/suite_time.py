"""How long the test suite takes here: the README's command (or the quick tier) timed once, with its
slowest tests.

    python -m experiments.suite_time [--tier full|quick] [--out docs/data/suite]

Runs ``python -m pytest -n 2`` (``--tier quick`` adds ``-m "not slow"``) from the repository root
with a cold compilation cache (the suite makes its own), and writes ``<tier>.json`` into
``--out``: the wall seconds, the tests passed, failed and skipped, the seconds of every test, the
slowest 15 and the files' totals, with the provenance (command, commit, versions, machine). It
prints the table of docs/results/runtime.md. A run with a failing test is recorded too, marked so.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from experiments.common import markdown_table, write_json
from zospi_jax.storage.provenance import provenance

ROOT = Path(__file__).resolve().parents[1]
TIERS = {"full": [], "quick": ["-m", "not slow"]}
_DURATION = re.compile(r"^([0-9.]+)s (call|setup|teardown)\s+(\S+)")
_COUNT = re.compile(r"(\d+) (passed|failed|skipped|errors?|deselected)")


def parse(output: str) -> dict:
    """The per-test seconds (setup, call and teardown summed) and the counts of a pytest run's
    output (``--durations=0``)."""
    seconds: dict[str, float] = {}
    for line in output.splitlines():
        found = _DURATION.match(line.strip())
        if found:
            seconds[found.group(3)] = round(seconds.get(found.group(3), 0.0) + float(found.group(1)), 2)
    last = [line for line in output.splitlines() if " in " in line and ("passed" in line or "failed" in line)]
    counts = {kind.rstrip("s") if kind.startswith("error") else kind: int(n)
              for n, kind in _COUNT.findall(last[-1] if last else "")}
    files: dict[str, float] = {}
    for test, s in seconds.items():
        files[test.split("::")[0]] = round(files.get(test.split("::")[0], 0.0) + s, 2)
    return {"counts": counts, "seconds": seconds, "files": dict(sorted(files.items(), key=lambda kv: -kv[1]))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.suite_time", description=__doc__.splitlines()[0])
    parser.add_argument("--tier", choices=sorted(TIERS), default="full", help="full: the README's command; quick: "
                        "-m 'not slow'")
    parser.add_argument("--out", type=Path, default=Path("docs/data/suite"), help="folder of <tier>.json")
    args = parser.parse_args(argv)
    command = [sys.executable, "-m", "pytest", "-n", "2", *TIERS[args.tier], "-q", "-p", "no:cacheprovider",
               "--durations=0"]
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}  # cold, as in CI
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    found = parse(done.stdout)
    slowest = sorted(found["seconds"].items(), key=lambda kv: -kv[1])[:15]
    record = {"tier": args.tier, "pytest": command[1:], "returncode": done.returncode, "wall_s": round(wall, 1),
              "sum_of_tests_s": round(sum(found["seconds"].values()), 1), "counts": found["counts"],
              "slowest": dict(slowest), "files": found["files"], "seconds": found["seconds"],
              "cpus": os.cpu_count(), "provenance": provenance()}
    write_json(args.out / f"{args.tier}.json", record)
    print(markdown_table(["tier", "wall", "tests passed", "failed", "sum of the tests' seconds"],
                         [[args.tier, f"{wall / 60:.1f} min", found["counts"].get("passed", 0),
                           found["counts"].get("failed", 0), f"{record['sum_of_tests_s']:.0f}"]]), end="")
    print(markdown_table(["slowest tests", "s"], [[name, f"{s:.0f}"] for name, s in slowest]), end="")
    print(f"(wrote {args.out / (args.tier + '.json')}; pytest exit {done.returncode})")
    return 0 if done.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
