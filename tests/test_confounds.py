"""experiments/confounds.py: the settings each cell trains with (against the stored cells and the
page's table, so that a rerun from today's code reproduces the page), and the script at its smoke
size: its cells, the pairings, the seeds a finished cell gains, the skip of finished cells."""

import json
import re
from pathlib import Path

import pytest

from experiments.confounds import (CELLS, ONLY_ON, Args, add_missing_seeds, cell_config, main, make_env_object,
                                   read_cells, resolved_settings, update_counts)
from zospi_jax import Config

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "confounds"


def test_cells_train_the_settings_they_name():
    args = Args()
    one = cell_config("maze16", "td3", "b256x1", args)
    ten = cell_config("maze16", "zospi+xi", "b25x10", args)
    assert (one.algo, one.batch_size, one.updates_per_step / one.num_envs) == ("td3", 256, 1)
    assert (ten.algo, ten.batch_size, ten.updates_per_step / ten.num_envs) == ("zospi", 25, 10)
    xi = ten.algo_settings
    assert (xi.perturb_phi, xi.perturb_hidden, xi.n_local, xi.n_global) == (0.05, "64x64", 25, 25)
    assert dict(kv.split("=") for kv in ten.env_kwargs) == {"size": "16"}
    idp = make_env_object("idp")
    assert (idp.observation_size, idp.action_size, idp.backend) == (8, 1, "generalized")


@pytest.mark.parametrize("setting", ["b25x10", "b256x1"])
def test_each_zospi_cell_has_a_td3_cell_of_the_same_updates_actor_steps_and_targets(setting):
    args = Args()
    counts = {m: update_counts(cell_config("maze16", m, setting, args)) for m in ("zospi", "td3", "td3-actor1", "zospi-actor2")}
    assert counts["zospi"] == counts["td3-actor1"] and counts["zospi-actor2"] == counts["td3"]
    assert counts["zospi"]["critic updates"] == counts["td3"]["critic updates"]
    assert counts["zospi"]["actor steps"] == 2 * counts["td3"]["actor steps"]  # what "the same updates" left unmatched
    if setting == "b25x10":
        assert counts["zospi"] == {"critic updates": 100_000, "actor steps": 100_000, "target updates": 50_000}


def _page_settings() -> dict[tuple[str, str], dict[str, str]]:
    """The settings table of docs/results/confounds.md: (env, cell) -> its columns."""
    page = (ROOT / "docs" / "results" / "confounds.md").read_text()
    block = page.split("<!-- settings -->", 1)[1].split("<!-- /settings -->", 1)[0]
    lines = [line for line in block.splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = [dict(zip(header, (c.strip() for c in line.strip("|").split("|")))) for line in lines[2:]]
    return {(row["env"], row["cell"]): row for row in rows}


def test_a_rerun_from_todays_code_trains_what_the_page_and_the_stored_cells_say():
    """Every stored cell's config is the one today's cell_config builds (candidates, batch, updates,
    schedules, widths, all of it), and the page's settings table lists what both resolve to."""
    page = _page_settings()
    stored = {(c["env"], f"{c['method']}-{c['setting']}"): c for c in read_cells(DATA)}
    assert stored and set(stored) <= set(page)
    for (env, name), row in page.items():
        method, setting = name.rsplit("-", 1)
        today = cell_config(env, method, setting, Args())
        resolved = {k: str(v) for k, v in resolved_settings(today).items()}
        assert {k: row[k] for k in resolved} == resolved, (env, name)
        if (env, name) in stored:
            assert Config.from_dict(stored[(env, name)]["config"], drop_foreign=True) == today, (env, name)


def test_confounds_script_writes_its_cells_pairs_them_and_adds_seeds(tmp_path, capsys):
    chosen = ("zospi-b25x10", "td3-b25x10", "td3-actor1-b25x10", "zospi-actor2-b25x10")
    args = Args(out=tmp_path, envs=("maze16",), cells=chosen, seeds=2, smoke=True)
    table = main(args)
    cells = read_cells(tmp_path)
    assert sorted(f"{c['method']}-{c['setting']}" for c in cells) == sorted(chosen)
    assert len(CELLS) == 9 and set(ONLY_ON.values()) == {("maze16",)}
    first, matched = table.split("Each ZOSPI cell beside", 1)
    rows = [line for line in first.splitlines() if line.startswith("| maze16")]
    assert len(rows) == 4
    for row in rows:  # the P(method > TD3) column is filled exactly for the ZOSPI rows
        cols = [c.strip() for c in row.strip("|").split("|")]
        assert (cols[-1] == "") == cols[2].startswith("td3"), row
    pairs = [[c.strip() for c in line.strip("|").split("|")][2:4] for line in matched.splitlines() if line.startswith("| maze16")]
    assert pairs == [["zospi", "td3-actor1"], ["zospi-actor2", "td3"]]
    assert (tmp_path / "settings.md").read_text().count("| maze16") == 4
    # A finished cell gains the seeds it lacks, and keeps the ones it has.
    path = tmp_path / "cells" / "maze16-td3-b25x10.json"
    before = json.loads(path.read_text())
    # (two more seeds: a population of two, the cell's own program, found in the compilation cache)
    add_missing_seeds(tmp_path, "maze16", "td3", "b25x10", Args(out=tmp_path, envs=("maze16",), seeds=4, smoke=True))
    after = json.loads(path.read_text())
    assert after["seeds"] == [0, 1, 2, 3] and after["eval_return"][:2] == before["eval_return"] and len(after["wall_s"]) == 2
    capsys.readouterr()
    main(args)
    assert capsys.readouterr().out.count("done already") == 4
    assert (tmp_path / "curves.png").stat().st_size > 0
