"""The width study's and Figure 3's report builders on fixture run files, and the width study's calls."""

import json

import numpy as np
import pytest

from experiments import fig3_walker2d, width_study


def _run(algo, width, finals, run_s, complete=True):
    returns = [[0.0, f / 2, f] for f in finals]
    return dict(task="hopper", algo=algo, config={"num_envs": width},
                steps=[10240, 20480, 30720][: 3 if complete else 2],
                returns=[r if complete else r[:2] for r in returns], run_s=run_s, compile_s=60.0, complete=complete,
                versions={"device": "NVIDIA H200"})


def test_width_report_from_run_files(tmp_path):
    for algo, width, finals, run_s in (("zospi", 8, [100.0, 300.0], 900.0), ("zospi", 40, [200.0, 200.0], 300.0),
                                       ("td3", 8, [50.0, 50.0], 400.0)):
        runs = tmp_path / f"envs-{width}" / "runs"
        runs.mkdir(parents=True, exist_ok=True)
        (runs / f"hopper-{algo}.json").write_text(json.dumps(_run(algo, width, finals, run_s)))
    assert width_study.main(["--out", str(tmp_path), "--report-only"]) == 0
    table = (tmp_path / "width.md").read_text().splitlines()
    assert table[2].startswith("| hopper | TD3 (ours) | 8 | 30720 | 2 | 50 +- 0 | 25 +- 0 | 50 [50, 50] | 400 | 60 |")
    assert table[3].startswith("| hopper | ZOSPI (ours) | 8 | 30720 | 2 | 200 +- 100 |")
    assert table[4].startswith("| hopper | ZOSPI (ours) | 40 | 30720 | 2 | 200 +- 0 |") and "NVIDIA H200" in table[4]
    assert (tmp_path / "width.png").stat().st_size > 0


def test_width_study_trains_each_width_through_the_locomotion_script(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(width_study.locomotion, "main", calls.append)
    monkeypatch.setattr(width_study, "report", lambda out: "")
    assert width_study.main(["--out", str(tmp_path), "--widths", "8", "512", "--algos", "td3", "--resume"]) == 0
    assert calls == [["--out", str(tmp_path / f"envs-{w}"), "--tasks", "hopper", "--algos", "td3", "--steps", "307200",
                      "--eval-every", "30720", "--seeds", "5", "--num-envs", str(w), "--resume"] for w in (8, 512)]


def test_a_width_that_does_not_divide_the_interval_stops_before_any_training(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(width_study.locomotion, "main", calls.append)
    with pytest.raises(SystemExit):
        width_study.main(["--out", str(tmp_path), "--widths", "8", "100"])
    assert calls == [] and "100 envs must divide the evaluation interval (30720 steps)" in capsys.readouterr().err


def test_fig3_table_and_figure_from_a_sweep_results_file(tmp_path):
    rows = ["member,label,seed,env_steps,eval_return,eval_return_std"]
    for member, (label, seed, final) in enumerate([("N(0.1)", 0, 400.0), ("N(0.1)", 1, 600.0), ("TD3", 0, 300.0)]):
        rows += [f"{member},{label},{seed},50000.0,1.0,0.0", f"{member},{label},{seed},100000.0,{final},0.0"]
    (tmp_path / "results.csv").write_text("\n".join(rows) + "\n")
    assert fig3_walker2d.main(["--sweep", str(tmp_path)]) == 0
    table = (tmp_path / "fig3.md").read_text()
    assert "| N(0.1) | 2 | 500 +- 100 | 500 [400, 600] | 533 |" in table
    assert "| TD3 | 1 | 300 +- 0 | 300 [300, 300] | 342 |" in table and "at 100000 steps" in table
    assert (tmp_path / "fig3.png").stat().st_size > 0
    scores, steps = fig3_walker2d.finals(tmp_path / "results.csv")
    assert steps == 100000 and np.allclose(scores["N(0.1)"], [400.0, 600.0])


def test_the_fig3_sweep_file_loads_with_one_update_per_interaction():
    from zospi_jax.run.sweep import load_sweep, plan_calls

    root = width_study.Path(__file__).parents[1]
    sweep = load_sweep(root / "experiments" / "sweeps" / "fig3_local_range_walker2d.yaml")
    assert sorted({m.label for m in sweep.members}) == sorted(fig3_walker2d.PAPER)
    assert len(sweep.members) == 30 and all(m.config.num_envs == m.config.updates_per_step == 40 for m in sweep.members)
    assert all(m.config.total_steps == 100_000 and m.config.env == "walker2d" for m in sweep.members)
    assert sorted(len(c) for c in plan_calls(sweep, list(range(30)))) == [5, 5, 5, 15]  # 4 compiled groups


def test_a_sweep_without_matplotlib_still_writes_its_results(tmp_path, monkeypatch):
    """The GPU machine has no matplotlib: the sweep's results.csv (all fig3_walker2d.py needs) is written anyway."""
    from zospi_jax.run import sweep as sweeps

    path = tmp_path / "s.yaml"
    path.write_text("base: {env_kwargs: {size: 2}}\nseeds: 1\nvariants:\n  - {label: zospi}\n  - {label: TD3, algo: td3}\n")
    plan = sweeps.load_sweep(path)
    (tmp_path / "members").mkdir()
    for m in plan.members:
        metrics = {k: np.array([1.0, 2.0]) for k in sweeps.MEMBER_FIELDS}
        (tmp_path / "members" / f"{m.id}.csv").write_text(sweeps._member_csv(metrics))

    def no_matplotlib(*args):
        raise ImportError("No module named 'matplotlib'")

    monkeypatch.setattr(sweeps, "_plot", no_matplotlib)
    sweeps.write_results(plan, tmp_path)
    scores, steps = fig3_walker2d.finals(tmp_path / "results.csv")
    assert sorted(scores) == ["TD3", "zospi"] and steps == 2 and scores["TD3"] == [2.0]
