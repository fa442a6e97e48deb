"""experiments/baselines.py at its smoke size: cells, the skip of finished cells, the table."""

import json

from experiments.baselines import Args, main, read_cells


def test_baselines_script_writes_cells_table_and_skips_finished_cells(tmp_path, capsys):
    args = Args(out=tmp_path, tasks=("two_peak",), algos=("td3", "sac"), seeds=2, smoke=True)
    table = main(args)
    cells = read_cells(tmp_path)
    assert [(c["task"], c["algo"]) for c in cells] == [("two_peak", "sac"), ("two_peak", "td3")]
    assert all(len(c["eval_return"]) == 2 and len(c["eval_return"][0]) == len(c["env_steps"]) == 2 for c in cells)
    assert "| two_peak | sac |" in table and "| two_peak | td3 |" in table
    sac = cells[0]["eval_return"]
    finals = ", ".join(f"{curve[-1]:.1f}" for curve in sac)
    assert f"| two_peak | sac | {finals} |" in table
    assert json.loads((tmp_path / "versions.json").read_text())["args"]["seeds"] == 2
    assert (tmp_path / "curves.png").stat().st_size > 0
    capsys.readouterr()
    again = main(args)  # both cells finished: nothing retrains, the table is the same
    assert again == table and capsys.readouterr().out.count("done already") == 2
    assert main(Args(out=tmp_path, report_only=True)) == table
