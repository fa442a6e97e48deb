"""docs/results/runtime.md holds what the data files say: its start-up table is
``experiments.startup.table`` of docs/data/startup/startup.json and its suite table is
``experiments.suite_time.table`` of docs/data/suite/*.json, its compile table
``experiments.compile_time.table`` of docs/data/compile/compile.json."""

import json
from pathlib import Path

from experiments import compile_time, startup, suite_time

ROOT = Path(__file__).parent.parent
PAGE = ROOT / "docs/results/runtime.md"


def _between(text: str, name: str) -> str:
    return text.split(f"<!-- {name} -->\n")[1].split(f"<!-- /{name} -->")[0]


def test_the_pages_tables_are_the_data_files():
    text = PAGE.read_text()
    assert _between(text, "startup") == startup.table(json.loads((ROOT / "docs/data/startup/startup.json").read_text()))
    records = [json.loads((ROOT / f"docs/data/suite/{tier}.json").read_text()) for tier in ("full", "quick")]
    assert _between(text, "suite") == suite_time.table(records)
    assert all(r["counts"].get("failed", 0) == 0 and r["returncode"] == 0 for r in records)
    assert (ROOT / "docs/figures/suite/seconds-per-file.png").stat().st_size > 0
    record = json.loads((ROOT / "docs/data/compile/compile.json").read_text())
    assert _between(text, "compile") == compile_time.table(record)
    assert set(record["flags"]) == set(compile_time.FLAGS) and record["provenance"]["commit"]
