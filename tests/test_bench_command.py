"""zospi bench / zospi_jax.bench: the report's arithmetic on a fake clock, and the command's
checks and files. Timing assertions belong in benchmarks, not here."""

import json

import pytest

from zospi_jax import Config
from zospi_jax.run.bench import bench

TINY = dict(total_steps=64, eval_every=32, num_envs=4, updates_per_step=8, batch_size=8, eval_episodes=2,
            env_kwargs={"size": 8}, actor_hidden=(8,), critic_hidden=(8,), n_local=2, n_global=2)


class FakeClock:
    """Each reading advances by ``dt``; a timed call reads the clock twice, so it lasts ``dt``."""

    def __init__(self):
        self.now, self.dt = 0.0, 0.5

    def __call__(self):
        self.now += self.dt
        return self.now


def test_report_arithmetic_on_a_fake_clock(monkeypatch):
    """The report's figures from the timings, on a fake clock. The programs stand in for the
    compiled ones (those are the command's test below): the timing itself is the real
    ``best_times``, reading the clock as it does for them."""
    import numpy as np

    from zospi_jax.run import bench as bench_module

    clock = FakeClock()

    def say(line):  # td3's calls last twice as long as zospi's
        clock.dt = 1.0 if line.startswith("td3") else 0.5

    def compile_seconds(config, *, env=None, population=1, clock):
        start = clock()
        return clock() - start

    def time_parts(config, *, env=None, population=1, iterations=20, repeats=2, parts=None, clock, say):
        names = bench_module.default_parts(config)
        say(f"{config.algo}: timing {', '.join(names)}")
        best = bench_module.best_times({name: (lambda: np.zeros(()), ()) for name in names}, repeats=repeats,
                                       clock=clock)
        return {name: best[name] / iterations for name in names}

    monkeypatch.setattr(bench_module, "compile_seconds", compile_seconds)
    monkeypatch.setattr(bench_module, "time_parts", time_parts)
    report = bench(Config.from_dict(TINY), population=2, against=("td3",), iterations=4, repeats=2, clock=clock, say=say)
    zospi, td3 = report.rows
    assert (zospi.algo, td3.algo) == ("zospi", "td3")
    assert zospi.compile_s == 0.5 and td3.compile_s == 1.0
    assert zospi.seconds == {"step": 0.125, "collect": 0.125, "learn": 0.125, "scoring": 0.125}
    assert set(td3.seconds) == {"step", "collect", "learn"} and td3.scoring_share is None  # no zeroth-order step
    # 4 envs x 2 members per 0.125 s; 8 updates x 2 members per 0.125 s.
    assert zospi.env_steps_per_s == 64.0 and zospi.env_steps_per_s_per_agent == 32.0
    assert zospi.updates_per_s == 128.0 and zospi.updates_per_s_per_agent == 64.0
    assert zospi.scoring_share == 1.0
    assert report.ratios() == {"zospi": 1.0, "td3": 2.0}
    table = report.table().splitlines()
    assert table[1].split()[:3] == ["zospi", "0.5", "125.00"] and table[2].split()[:3] == ["td3", "1.0", "250.00"]
    assert " 2.00 " in table[2] and " 1.00 " in table[1]
    # Every column is explained under the table; the scoring share is of the whole step.
    notes = " ".join(table[3:])
    for column in ("compile s", "step ms", "collect ms", "learn ms", "env steps/s", "per agent", "scoring", "vs first",
                   "memory"):
        assert f"{column} = " in notes, column
    assert "100%" in table[1] and "of {iterations}" not in notes and "4 iterations" in notes
    as_json = report.to_dict()
    assert as_json["rows"][1]["time_over_first"] == 2.0 and as_json["population"] == 2
    assert zospi.memory_source in ("estimate", "device peak") and zospi.memory_bytes > 0


def test_bench_command_checks_first_then_writes_json_with_provenance(tmp_path, capsys):
    from zospi_jax.cli import main

    assert main(["bench", "--against", "sax"]) == 2
    assert "unknown algorithm 'sax'" in capsys.readouterr().err
    assert main(["bench", "--population", "0"]) == 2
    assert main(["bench", "--out", str(tmp_path / "missing" / "b.json")]) == 2
    assert main(["bench", "--env", "four_solution_maze", "--env-kwargs", "size=abc"]) == 2
    assert not list(tmp_path.iterdir())
    capsys.readouterr()
    args = ["bench", "--total-steps", "64", "--eval-every", "32", "--num-envs", "4", "--updates-per-step", "8",
            "--batch-size", "8", "--eval-episodes", "2", "--env-kwargs", "size=8", "--actor-hidden", "8",
            "--critic-hidden", "8", "--n-local", "2", "--n-global", "2", "--iterations", "2",
            "--repeats", "1", "--population", "2", "--out", str(tmp_path / "b.json")]
    assert main(args) == 0
    out, err = capsys.readouterr()
    rows = out.split("\n\n")[0].splitlines()
    assert rows[0].startswith("algo") and [line.split()[0] for line in rows[1:]] == ["zospi"]
    assert "zospi bench: zospi: compiling the training chunk" in err
    report = json.loads((tmp_path / "b.json").read_text())
    assert report["provenance"]["versions"]["jax"] and [r["algo"] for r in report["rows"]] == ["zospi"]
    assert report["config"]["num_envs"] == 4 and report["population"] == 2


def test_learn_is_timed_as_the_step_runs_it(monkeypatch):
    """The learn part is the trainer's own learning stage, the function the step calls, not a
    program of its own: so the parts and the whole measure the same code."""
    from zospi_jax import trainer as training
    from zospi_jax.run import bench as bench_module

    seen = []
    real = training.make_learn

    def spy(parts):
        learn = real(parts)
        seen.append(learn.learn)
        return learn

    monkeypatch.setattr(training, "make_learn", spy)
    trainer = training.make_trainer(Config.from_dict(TINY))
    assert trainer.learn is seen[-1]
    calls = []
    monkeypatch.setattr(bench_module, "make_trainer", lambda config, env=None: _counting(training.make_trainer(config, env), calls))
    bench_module.time_parts(Config.from_dict(TINY), parts=("learn",), iterations=2, repeats=1)
    assert calls == ["learn"]


def _counting(trainer, calls):
    def learn(*args):
        calls.append("learn")
        return trainer.learn(*args)
    return trainer._replace(learn=learn)


def test_parts_are_timed_interleaved_so_a_passing_load_reaches_each_alike():
    """A load that arrives halfway through the timing would slow only the parts timed last if the
    parts were timed one after another (the scoring pass measured above the step that holds it);
    interleaved, every part gets its quiet repeat."""
    import numpy as np

    from zospi_jax.run.bench import best_times

    now, order = [0.0], []
    costs = {"step": 1.0, "scoring": 0.9}

    def program(name):
        def run():
            order.append(name)
            timed = len(order) - len(costs)  # the warm-ups come first
            load = 2.0 if timed > 3 else 1.0  # the second half of the six timed calls is loaded
            now[0] += costs[name] * load
            return np.zeros(())
        run.__name__ = name
        return run

    best = best_times({name: (program(name), ()) for name in costs}, repeats=3, clock=lambda: now[0])
    assert order == ["step", "scoring"] * 4  # warm-ups, then each repeat times every part in turn
    assert best == pytest.approx({"step": 1.0, "scoring": 0.9})
    # One after another (the old way), the scoring pass would be timed loaded only: 1.8 s, 180% of the step.


def test_no_share_over_100_percent_is_printed():
    """A scoring pass timed above its own step is noise, not a share: the row says n/a* and the
    table says why."""
    from zospi_jax.run.bench import AlgoCost, BenchReport

    def row(scoring):
        return AlgoCost("zospi", 1.0, {"step": 0.010, "collect": 0.001, "learn": 0.009, "scoring": scoring}, 800.0,
                        1000.0, 1, 1, "estimate", 2, "estimate")

    fine, over = row(0.006), row(0.0127)
    assert fine.scoring_share == pytest.approx(0.6) and not fine.scoring_over_step
    assert over.scoring_share is None and over.scoring_over_step
    table = BenchReport(Config(), 1, 20, [fine, over]).table()
    lines = table.splitlines()
    assert " 60% " in lines[1] and " n/a* " in lines[2] and "127%" not in table
    assert "n/a* = the scoring pass was timed above the whole step" in table
    assert "n/a*" not in BenchReport(Config(), 1, 20, [fine]).table()
    as_json = BenchReport(Config(), 1, 20, [fine, over]).to_dict()["rows"]
    assert as_json[1]["scoring_share"] is None and as_json[1]["scoring_over_step"] is True
