"""How long the test suite takes here: the README's command (or the quick tier) timed once, with its
slowest tests.

    python -m experiments.suite_time [--tier full|quick] [--out docs/data/suite]
    python -m experiments.suite_time --report-only        # the table and figure from the records

Runs ``python -m pytest -n 2`` (``--tier quick`` adds ``-m "not slow"``) from the repository root
with a cold compilation cache (the suite makes its own), and writes ``<tier>.json`` into
``--out``: the wall seconds, the tests passed, failed and skipped, the seconds of every test, the
slowest 15 and the files' totals, with the provenance (command, commit, versions, machine). It
prints the table of docs/results/runtime.md and redraws its figure (every tier recorded in
``--out``). A run with a failing test is recorded too, marked so.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

from experiments.common import markdown_table, write_record

ROOT = Path(__file__).resolve().parents[1]
TIERS = {"full": [], "quick": ["-m", "not slow"]}
_QUIET = ("-q", "-p", "no:cacheprovider", "--durations=0")
"""What the script adds to the command for its own reading (left out of the page's table)."""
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


def table(records: list[dict]) -> str:
    """docs/results/runtime.md's suite table, from ``<tier>.json`` records."""
    return markdown_table(["tier", "command", "wall", "tests passed", "failed", "sum of the tests' seconds", "slowest test"],
                          [[r["tier"], "`pytest " + shlex.join(a for a in r["pytest"][2:] if a not in _QUIET) + "`",
                            f"{r['wall_s'] / 60:.1f} min", r["counts"].get("passed", 0), r["counts"].get("failed", 0),
                            f"{r['sum_of_tests_s']:.0f} s", f"{next(iter(r['slowest']))} ({next(iter(r['slowest'].values())):.0f} s)"]
                           for r in records])


def plot(records: list[dict], path: Path, files: int = 15) -> Path:
    """Each tier's seconds per test file (the ``files`` largest of the first record), one bar
    group per file: where the suite's time goes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(records[0]["files"])[:files][::-1]
    fig, ax = plt.subplots(figsize=(8, 0.32 * len(names) + 1.2))
    height = 0.8 / len(records)
    for i, record in enumerate(records):
        ax.barh([k + i * height for k in range(len(names))], [record["files"].get(n, 0.0) for n in names],
                height=height, label=f"{record['tier']} ({record['wall_s'] / 60:.1f} min wall)")
    ax.set_yticks([k + 0.4 - height / 2 for k in range(len(names))], [n.removeprefix("tests/") for n in names], fontsize=8)
    ax.set_xlabel("seconds of the file's tests (both workers together)")
    ax.set_title(f"pytest -n 2 on {records[0].get('cpus', '?')} CPU cores, cold compilation cache")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.suite_time", description=__doc__.splitlines()[0])
    parser.add_argument("--tier", choices=sorted(TIERS), default="full", help="full: the README's command; quick: "
                        "-m 'not slow'")
    parser.add_argument("--out", type=Path, default=Path("docs/data/suite"), help="folder of <tier>.json")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/suite/seconds-per-file.png"),
                        help="the figure of every tier recorded in --out, redrawn after the run")
    parser.add_argument("--report-only", action="store_true", help="redraw the figure and print the table from "
                        "--out without running the suite")
    args = parser.parse_args(argv)
    if args.report_only:
        records = [json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))]
        if not records:
            parser.error(f"no <tier>.json in {args.out}")
        print(table(records), end="")
        print(f"(figure: {plot(records, args.figure)})")
        return 0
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
              "slowest": dict(slowest), "files": found["files"], "seconds": found["seconds"]}
    record = write_record(args.out / f"{args.tier}.json", record)
    print(table([record]), end="")
    print(markdown_table(["slowest tests", "s"], [[name, f"{s:.0f}"] for name, s in slowest]), end="")
    records = [json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))]
    print(f"(wrote {args.out / (args.tier + '.json')} and {plot(records, args.figure)}; pytest exit {done.returncode})")
    return 0 if done.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
