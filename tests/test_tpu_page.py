"""docs/results/tpu.md holds what the data files say: its one-chip table is the rows that
``experiments.tpu --table`` makes from docs/data/tpu/, every estimated column is labelled as an
estimate, and no derived rate is printed where the cost model gave no time."""

from pathlib import Path

from experiments import tpu as tpu_experiment

ROOT = Path(__file__).parent.parent
PAGE = ROOT / "docs/results/tpu.md"


def _between(text: str, name: str) -> list[str]:
    return text.split(f"<!-- {name} -->")[1].split(f"<!-- /{name} -->")[0].strip().splitlines()


def test_the_one_chip_table_is_the_data_files():
    text = PAGE.read_text()
    rows = _between(text, "one-chip")
    assert rows == tpu_experiment.table_rows(ROOT / "docs/data/tpu")
    assert {r.split(" | ")[1] for r in rows} == set(tpu_experiment.ENV_LABELS.values())  # both jobs, hopper too
    header = next(line for line in text.splitlines() if line.startswith("| algo | env | chip |"))
    for column in header.strip("| ").split(" | "):
        if any(word in column for word in ("ms", "/s", "ZOSPI/TD3", "largest")):
            assert column.startswith("est. "), column


def test_no_rate_is_derived_from_a_missing_estimate():
    for row in tpu_experiment.table_rows(ROOT / "docs/data/tpu"):
        cells = [c.strip() for c in row.strip("|").split("|")]
        step, steps_per_s, updates_per_s = cells[8], cells[9], cells[10]
        assert (step == "n/a") == (steps_per_s == "n/a") == (updates_per_s == "n/a"), row
        assert not any(c.startswith("-") for c in cells), row  # no negative time or rate
