"""experiments/confounds.py at its smoke size: the five cells, the table's pairing, the skip of
finished cells, and the settings each cell trains with."""

from experiments.confounds import CELLS, Args, cell_config, main, make_env_object, read_cells


def test_cells_train_the_settings_they_name():
    args = Args()
    one = cell_config("maze16", "td3", "b256x1", args)
    ten = cell_config("maze16", "zospi+xi", "b25x10", args)
    assert (one.algo, one.batch_size, one.updates_per_step / one.num_envs, one.algo_kwargs) == ("td3", 256, 1, ())
    assert (ten.algo, ten.batch_size, ten.updates_per_step / ten.num_envs) == ("zospi", 25, 10)
    assert ten.algo_settings.perturb_phi == 0.05 and ten.algo_settings.perturb_hidden == "64x64" and dict(kv.split("=") for kv in ten.env_kwargs) == {"size": "16"}
    idp = make_env_object("idp")
    assert (idp.observation_size, idp.action_size, idp.backend) == (8, 1, "generalized")


def test_confounds_script_writes_its_cells_and_pairs_each_with_td3_at_its_setting(tmp_path, capsys):
    chosen = ("zospi-b256x1", "td3-b256x1", "zospi-b25x10", "td3-b25x10", "zospi+xi-b25x10")
    args = Args(out=tmp_path, envs=("maze16",), cells=chosen, seeds=2, smoke=True)
    table = main(args)
    cells = read_cells(tmp_path)
    assert sorted(f"{c['method']}-{c['setting']}" for c in cells) == sorted(chosen)
    assert len(CELLS) == 5
    rows = [line for line in table.splitlines() if line.startswith("| maze16")]
    assert len(rows) == 5
    for row in rows:  # the P(method > TD3) column is filled exactly for the non-TD3 rows
        cells_of_row = [c.strip() for c in row.strip("|").split("|")]
        assert (cells_of_row[-1] == "") == (cells_of_row[2] == "td3"), row
    capsys.readouterr()
    assert main(args) == table and capsys.readouterr().out.count("done already") == 5
    assert (tmp_path / "curves.png").stat().st_size > 0
