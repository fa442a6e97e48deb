"""How long the command line takes to start: each command timed in fresh processes, side by side.

    python -m experiments.startup [--repeats 7] [--out docs/data/startup]

Runs every command of ``COMMANDS`` ``--repeats`` times, in turn (so that a load on the machine
falls on all of them alike), and writes ``startup.json`` (each command's wall seconds, their
median and range, and which of jax, brax and ``mujoco.mjx`` the command imported) with its
provenance into ``--out``, then prints the table of docs/results/runtime.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from experiments.common import fresh_python, markdown_table, write_record

_REPORT = ("import sys, atexit; atexit.register(lambda: print('MODULES', json.dumps(sorted(m for m in "
           "('jax', 'brax', 'mujoco.mjx') if m in sys.modules)), file=sys.stderr)); import json; ")
COMMANDS = {
    "zospi --help": "from zospi_jax.cli import main; main(['--help'])",
    "zospi envs": "from zospi_jax.cli import main; main(['envs'])",
    "zospi algos": "from zospi_jax.cli import main; main(['algos'])",
    "import jax": "import jax",
    "import ml_dtypes": "import ml_dtypes",
}
"""Each command as the Python code a fresh interpreter runs (``zospi X`` is ``cli.main(['X'])``)."""


def table(record: dict) -> str:
    """docs/results/runtime.md's startup table, from a ``startup.json``."""
    return markdown_table(["command", "median s", "range s", "imports"],
                          [[name, f"{r['median']:.2f}", f"{r['min']:.2f}-{r['max']:.2f}", ", ".join(r["imports"]) or "-"]
                           for name, r in record["results"].items()])


def time_once(code: str) -> tuple[float, list[str]]:
    """Wall seconds of one fresh ``python -c code``, and the heavy modules it had imported."""
    start = time.perf_counter()
    done = fresh_python(f"startup: {code!r}", _REPORT + code)
    seconds = time.perf_counter() - start
    line = [ln for ln in done.stderr.splitlines() if ln.startswith("MODULES ")][-1]
    return seconds, json.loads(line.partition(" ")[2])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.startup", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="fresh processes per command (default 7)")
    parser.add_argument("--out", type=Path, default=Path("docs/data/startup"), help="folder of startup.json")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be positive")
    seconds: dict[str, list[float]] = {name: [] for name in COMMANDS}
    imported: dict[str, list[str]] = {}
    for _ in range(args.repeats):
        for name, code in COMMANDS.items():
            took, modules = time_once(code)
            seconds[name].append(round(took, 4))
            imported[name] = modules
    rows = {name: {"seconds": s, "median": statistics.median(s), "min": min(s), "max": max(s),
                   "imports": imported[name]} for name, s in seconds.items()}
    import ml_dtypes

    record = write_record(args.out / "startup.json", {"repeats": args.repeats, "commands": COMMANDS, "results": rows,
                                                      "ml_dtypes": ml_dtypes.__version__})
    print(table(record), end="")
    print(f"({args.repeats} fresh processes each; ml_dtypes {ml_dtypes.__version__}; wrote {args.out / 'startup.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
