"""experiments/zeroth_order.py at its smoke size: cells, diagnostics curves, the table."""

import pytest

from experiments.common import ScriptError
from experiments.zeroth_order import Args, cell_config, main, read_cells


def test_cells_vary_only_n_global_and_the_algorithm():
    configs = {c: cell_config(c, Args()) for c in ("td3", "zospi-global0", "zospi-global200")}
    assert configs["zospi-global0"].n_global == 0 and configs["zospi-global200"].n_global == 200
    assert {c.n_local for c in configs.values()} == {50} and configs["td3"].algo == "td3"
    assert configs["td3"].updates_per_step == configs["td3"].num_envs  # one update per interaction


def test_zeroth_order_script_records_where_the_winners_came_from(tmp_path):
    with pytest.raises(ScriptError, match="unknown nope"):
        main(Args(out=tmp_path, cells=("nope",)))
    table = main(Args(out=tmp_path, cells=("td3", "zospi-global10"), seeds=2, smoke=True))
    cells = read_cells(tmp_path)
    assert [c["cell"] for c in cells] == ["td3", "zospi-global10"]
    wins = cells[1]["curves"]["zo_from_global"]
    assert len(wins) == 2 and len(wins[0]) == len(cells[1]["env_steps"])
    assert "zo_from_global" not in cells[0]["curves"] and "q_gap" in cells[0]["curves"]
    row = [line for line in table.splitlines() if line.startswith("| zospi-global10")][0]
    assert row.split("|")[2].strip().endswith("]") and (tmp_path / "curves.png").stat().st_size > 0
