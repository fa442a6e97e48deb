"""experiments/gpu_queue.py on the CPU at tiny size, with a fake clock: a call stops at the time
limit partway and archives; a fresh folder restored from the archive finishes without redoing the
finished cells; a checkpoint over the cap restarts its cell; --status says all of it. And every
command of the real queue parses with its script's own arguments."""

from __future__ import annotations

import csv
import importlib
import json
import tarfile
from pathlib import Path

import tyro

from experiments import gpu_queue as gq

TINY_SWEEP = """\
name: tiny
base: {env_kwargs: {size: 8}, total_steps: 200, eval_every: 100, num_envs: 2, batch_size: 8, actor_hidden: [8],
       critic_hidden: [8], start_steps: 50, eval_episodes: 2, n_local: 2, n_global: 2, updates_per_step: 1}
seeds: 2
max_population: 2
"""


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def counter_cell(name: str, chunks: int, chunk_s: float, checkpoint_bytes: int, clock: FakeClock) -> gq.Cell:
    """A chunked cell like a locomotion run: ``ckpt/state.bin`` is its checkpoint (the chunks done,
    padded to ``checkpoint_bytes``); each chunk writes chunks/<i>.txt with the generation that ran it
    and takes ``chunk_s`` seconds of the fake clock. Without the checkpoint it starts again."""

    def run(call: gq.Call) -> None:
        ckpt = call.out / "ckpt" / "state.bin"
        done = int(ckpt.read_bytes().split(b"\0")[0]) if ckpt.is_file() else 0
        if not done:
            for old in (call.out / "chunks").glob("*.txt"):
                old.unlink()
        generation = json.loads((call.state / "queue.json").read_text())["generation"]
        for i in range(done, min(chunks, done + call.max_chunks)):
            clock.t += chunk_s
            (call.out / "chunks").mkdir(parents=True, exist_ok=True)
            (call.out / "chunks" / f"{i}.txt").write_text(str(generation))
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            ckpt.write_bytes(str(i + 1).encode().ljust(checkpoint_bytes, b"\0"))
        if len(list((call.out / "chunks").glob("*.txt"))) == chunks:
            ckpt.unlink()

    return gq.Cell(name, f"{chunks} chunks of {chunk_s} s", run=run, cost_s=chunks * chunk_s, chunks=chunks,
                   done=lambda out: len(list((out / "chunks").glob("*.txt"))) == chunks,
                   units=lambda out: (len(list((out / "chunks").glob("*.txt"))), chunks), checkpoints=("ckpt/*",))


def report(call: gq.Call) -> None:
    rows = list(csv.DictReader((gq.cell_dir(call.state, "tiny-sweep") / "results.csv").open()))
    chunks = {name: sorted(p.read_text() for p in (gq.cell_dir(call.state, name) / "chunks").glob("*.txt"))
              for name in ("big", "small")}
    (call.out / "report.json").write_text(json.dumps(dict(members=sorted({r["member"] for r in rows}), chunks=chunks)))


def tiny_queue(tmp_path: Path, clock: FakeClock) -> list[gq.Cell]:
    sweep = tmp_path / "tiny.yaml"
    sweep.write_text(TINY_SWEEP)
    return [
        gq.sweep_cell("tiny-sweep", str(sweep), 5, "a real two-member maze sweep"),
        counter_cell("big", 3, 100, 4096, clock),  # its checkpoint is over the cap below
        counter_cell("small", 3, 20, 100, clock),
        gq.Cell("blocked", "code that does not exist", run=report, needs=lambda: "needs the moon"),
        gq.Cell("report", "reads the others", run=report, after=("tiny-sweep", "big", "small", "blocked"),
                done=gq.files_done("report.json")),
    ]


def _status(capsys, queue, state: Path, clock) -> dict[str, str]:
    capsys.readouterr()
    gq.main(["--status", "--state", str(state)], queue=queue, clock=clock)
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].startswith("summary: ")
    return {line.split()[2]: line for line in lines[1:-1]}


def test_queue_stops_archives_restores_and_finishes(tmp_path, capsys):
    clock = FakeClock()
    queue = tiny_queue(tmp_path, clock)
    first, archive = tmp_path / "first", tmp_path / "out" / "queue.tgz"
    flags = ["--checkpoint-cap-mib", "0.001", "--reserve", "25", "--matmul-precision", "highest"]
    # call 1: 250 s after the reserve: the sweep, two chunks of big (200 s), two of small (40 s), then out of time
    gq.main(["--time-limit", "275", "--state", str(first), "--archive", str(archive), "--restore",
             str(tmp_path / "absent.tgz"), *flags], queue=queue, clock=clock)
    out = capsys.readouterr().out
    assert "no archive at" in out and "cells/big" in out  # restore tolerated the missing file; big left out
    q1 = json.loads((first / "queue.json").read_text())
    assert q1["generation"] == 1 and q1["cells"]["big"]["checkpoint_left_out_mib"] > 0
    sweep_dir = gq.cell_dir(first, "tiny-sweep")
    results = (sweep_dir / "results.csv").read_text()
    assert len(list(csv.DictReader(results.splitlines()))) == 4  # 2 members x 2 evaluations
    provenance = json.loads((sweep_dir / "queue_provenance.json").read_text())
    assert provenance["finished"] and provenance["attempts"][0]["matmul_precision"] == "highest"
    assert provenance["attempts"][0]["card"] and "zospi_jax.run.sweep" in provenance["attempts"][0]["command"]
    assert "jax" in provenance["versions"]
    assert [p.name for p in sorted((gq.cell_dir(first, "small") / "chunks").glob("*"))] == ["0.txt", "1.txt"]

    with tarfile.open(archive) as tar:
        names = set(tar.getnames())
        manifest = json.load(tar.extractfile("archive.json"))
    assert {"queue.json", "cells/tiny-sweep/results.csv", "cells/small/ckpt/state.bin"} <= names
    assert {n for n in names if n.startswith("cells/big/")} == {"cells/big/queue_provenance.json"}  # the record only
    assert [x["path"] for x in manifest["left_out"]] == ["cells/big"]

    status = _status(capsys, queue, first, clock)
    assert status["tiny-sweep"].startswith("done")
    assert status["big"].startswith("partway") and "2/3" in status["big"] and "archive cap" in status["big"]
    assert status["small"].startswith("partway") and "2/3" in status["small"]
    assert status["blocked"].startswith("needs") and "needs the moon" in status["blocked"]
    assert status["report"].startswith("waiting") and "big (partway)" in status["report"]

    # call 2, a bare machine: a fresh folder from the archive
    second, archive2 = tmp_path / "second", tmp_path / "out" / "queue2.tgz"
    gq.main(["--time-limit", "1000", "--state", str(second), "--restore", str(archive), "--archive", str(archive2),
             *flags], queue=queue, clock=clock)
    q2 = json.loads((second / "queue.json").read_text())
    assert q2["generation"] == 2
    assert len(q2["cells"]["tiny-sweep"]["attempts"]) == 1  # not run again
    assert (gq.cell_dir(second, "tiny-sweep") / "results.csv").read_text() == results
    assert len((gq.cell_dir(second, "tiny-sweep") / "calls.jsonl").read_text().splitlines()) == 1
    rep = json.loads((gq.cell_dir(second, "report") / "report.json").read_text())
    assert rep["members"] == ["s000-seed0", "s000-seed1"]
    assert rep["chunks"]["small"] == ["1", "1", "2"]  # went on from its restored checkpoint
    assert rep["chunks"]["big"] == ["2", "2", "2"]  # its checkpoint did not travel: started again
    status = _status(capsys, queue, second, clock)
    assert [name for name, line in status.items() if line.startswith("done")] == ["tiny-sweep", "big", "small", "report"]
    assert "ckpt" not in {p.parent.name for p in gq.cell_dir(second, "small").rglob("*")}

    # a folder as new as the archive is kept as it is
    marker = gq.cell_dir(second, "report") / "report.json"
    marker.write_text("kept")
    gq.restore(archive2, second, print)
    assert marker.read_text() == "kept"


def test_every_command_of_the_queue_parses(tmp_path):
    """Each cell's argv, filled in, is accepted by its script's own tyro arguments (the cells that
    need code not merged yet aside); the UCB cell takes the best setting of a finished sweep."""
    modules = {"zospi_jax.run.sweep": "SweepArgs"}
    sweep = gq.cell_dir(tmp_path, "maze-ucb")
    sweep.mkdir(parents=True)
    plan = [dict(id=f"s{i:03d}-seed{s}", label=f"phi={p} ensemble_size=5", seed=s, swept=dict(phi=p, ensemble_size=5))
            for i, p in enumerate((0.5, 2.0)) for s in (0, 1)]
    (sweep / "plan.json").write_text(json.dumps(plan))
    with (sweep / "results.csv").open("w") as f:
        f.write("member,label,seed,phi,ensemble_size,env_steps,eval_return\n")
        for m, final in zip(plan, (100.0, 300.0, 250.0, 260.0)):  # phi=0.5: mean 200; phi=2.0: 255
            f.write(f"{m['id']},{m['label']},{m['seed']},{m['swept']['phi']},5,1000,{final}\n")
    assert gq.best_ucb_setting(sweep)["setting"] == dict(phi=2.0, ensemble_size=5)
    args = gq.Args()
    seen = set()
    for cell in gq.cells():
        if cell.run is not None or cell.needs():  # a cell that needs code not merged yet may not parse yet
            continue
        argv = gq._fill(cell.command(tmp_path) if callable(cell.command) else cell.command, tmp_path / cell.name,
                        tmp_path, args)
        argv += ["--max-chunks", "1"] if cell.chunks else []
        module = importlib.import_module(argv[0])
        parsed = tyro.cli(getattr(module, modules.get(argv[0], "Args")), args=argv[1:])
        seen.add(argv[0])
        if cell.name == "maze-zospi_ucb":
            assert parsed.ucb_settings == ("phi=2.0", "ensemble_size=5")
            module.check_args(parsed)
    assert seen == {"zospi_jax.run.sweep", "experiments.maze_experiment", "experiments.locomotion",
                    "experiments.width_study", "experiments.bench_updates", "experiments.bench"}


def test_the_authors_cells_are_runnable():
    """The authors preset sets the perturbation network (by name, as presets give settings), so
    the queue's authors cells are not held back as needing it."""
    assert gq.needs_perturbation() is None


def test_the_matched_locomotion_cells_come_first_then_the_maze_then_the_tables():
    names = [c.name for c in gq.cells()]
    assert names[:6] == ["hopper-zospi-authors", "hopper-td3-matched", "hopper-td3-1update",
                         "walker2d-zospi-authors", "walker2d-td3-matched", "walker2d-td3-1update"]
    first_maze, first_table = names.index("maze-ucb-prune"), names.index("hopper-zospi")
    assert all(n.startswith("maze") for n in names[first_maze:first_table]) and first_maze == 6
    assert names.index("hopper-td3-rejax") < names.index("width-8-zospi") < names.index("bench-updates")


def test_the_matched_td3_cell_has_the_authors_zospi_critic_updates_actor_steps_and_targets(tmp_path):
    from experiments import locomotion

    by_name = {c.name: c for c in gq.cells()}
    configs = {}
    for name in ("hopper-zospi-authors", "hopper-td3-matched", "hopper-td3-1update"):
        argv = gq._fill(by_name[name].command, tmp_path / name, tmp_path, gq.Args())
        args = tyro.cli(locomotion.Args, args=argv[1:])
        configs[name] = locomotion.config_for("hopper", args.algos[0], args)
    zospi, td3, one = configs["hopper-zospi-authors"], configs["hopper-td3-matched"], configs["hopper-td3-1update"]
    assert (zospi.algo, td3.algo, one.algo) == ("zospi", "td3", "td3")
    for field in ("batch_size", "updates_per_step", "num_envs", "total_steps", "start_steps", "actor_hidden", "critic_hidden"):
        assert getattr(zospi, field) == getattr(td3, field), field
    schedule = lambda c: (c.algo_settings.actor_every, c.algo_settings.target_every)
    assert schedule(zospi) == schedule(td3) == (1, 2) and schedule(one) == (2, 2)
    assert one.updates_per_step == one.num_envs  # one update per interaction


def long_cell(name: str, cost_s: float, clock: FakeClock) -> gq.Cell:
    """A cell whose state does not travel, of ``cost_s`` seconds (it finishes at once here)."""
    def run(call: gq.Call) -> None:
        call.out.mkdir(parents=True, exist_ok=True)
        (call.out / "done.txt").write_text("done")
    return gq.Cell(name, f"{cost_s} s, its state stays on the machine", run=run, cost_s=cost_s, travels=False,
                   done=gq.files_done("done.txt"))


def test_a_cell_of_two_calls_starts_only_while_device_time_holds_both(tmp_path, capsys):
    clock = FakeClock()
    queue = [long_cell("two-calls", 900, clock), long_cell("one-call", 300, clock)]
    base = ["--time-limit", "540", "--reserve", "25", "--long", "--call-overhead", "90"]
    # 900 s with 515 s a call: two calls of 540 + 90 s = 1260 s of machine time
    gq.main([*base, "--state", str(tmp_path / "a"), "--time-available", "1200"], queue=queue, clock=clock)
    out = capsys.readouterr().out
    assert "[two-calls] not started: needs 2 calls in a row" in out and "[one-call] start" in out
    assert not (gq.cell_dir(tmp_path / "a", "two-calls") / "done.txt").exists()
    gq.main([*base, "--state", str(tmp_path / "b"), "--time-available", "1300"], queue=queue, clock=clock)
    assert "[two-calls] start" in capsys.readouterr().out
    gq.main([*base, "--state", str(tmp_path / "c")], queue=queue, clock=clock)  # no --time-available: no check
    assert "[two-calls] start" in capsys.readouterr().out
    assert gq.calls_needed(900, 515, 515) == 2 and gq.calls_needed(300, 515, 515) == 1
    assert gq.calls_needed(1100, 200, 515) == 3
