"""Faults, soaked: a training process killed with SIGKILL ten times at random moments (half of
them inside a checkpoint write) and resumed after each kill ends with the evaluations of an
uninterrupted run, bit for bit; a write that fails stops the run with one error and leaves the
last good checkpoint loadable; a truncated newest checkpoint is skipped for the one before it,
with one line that says so."""

from __future__ import annotations

import errno
import json
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from zospi_jax import Config
from zospi_jax.run import driver
from zospi_jax.storage import checkpointing

SMALL = dict(env_kwargs={"size": 8}, num_envs=4, eval_every=40, total_steps=1200, start_steps=80, batch_size=16,
             buffer_size=1200, eval_episodes=2, actor_hidden=(16,), critic_hidden=(16,), n_local=4, n_global=4,
             updates_per_step=2, checkpoint_every=40, keep_checkpoints=2)
"""30 chunks of 40 steps, a checkpoint after each."""

CHILD = """
import json, os, sys, time
from pathlib import Path
from zospi_jax import Config
from zospi_jax.run import driver
from zospi_jax.storage import checkpointing

# HANG_AT=k: the k-th checkpoint write of this process stops just before orbax's atomic rename,
# every file of the step written, and says INWRITE (the parent kills it there).
from orbax.checkpoint._src.path import atomicity
finalize, writes = atomicity.AtomicRenameTemporaryPath.finalize, []
async def hang(self, *args, **kwargs):
    if self.get_final().parent.name == "checkpoints":
        writes.append(self.get_final().name)
        if len(writes) == int(os.environ.get("HANG_AT", "0")):
            print("INWRITE", self.get_final().name, flush=True)
            time.sleep(600)
    return await finalize(self, *args, **kwargs)
atomicity.AtomicRenameTemporaryPath.finalize = hang

def chunk(report):
    print("CHUNK", report.env_steps, flush=True)
    time.sleep(float(sys.argv[3]))

config = Config.from_dict(json.loads(sys.argv[2]))
run_dir = Path(sys.argv[1])
resume = (run_dir / "config.json").is_file()
result = driver.run([config], run_dir=run_dir, resume=resume, start_over=True, progress=False, tensorboard=False,
                    on_chunk=chunk)
print("DONE", json.dumps({k: [float(x) for x in result.metrics[k][0]] for k in ("env_steps", "eval_return", "q_mean")}),
      flush=True)
"""


class Child:
    """One training process, its standard output read line by line on a thread."""

    def __init__(self, script: Path, run_dir: Path, pause: float, hang_at: int = 0):
        self.proc = subprocess.Popen([sys.executable, str(script), str(run_dir), json.dumps(SMALL), str(pause)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "HANG_AT": str(hang_at)})
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.strip())
        self.lines.put(None)

    def wait_for(self, word: str, count: int, timeout: float = 240.0) -> str | None:
        """The ``count``-th line starting with ``word``; None if the process ended first."""
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=end - time.monotonic())
            except queue.Empty:
                break
            if line is None:
                code = self.proc.wait(timeout=60)
                assert code in (0, -signal.SIGKILL), f"exit {code}: {self.proc.stderr.read()[-3000:]}"
                return None
            if line.startswith("DONE"):
                self.done = line
                return None
            if line.startswith(word):
                seen += 1
                if seen == count:
                    return line
        raise AssertionError(f"no {word!r} line within {timeout} s; stderr: {self.proc.stderr.read()[-2000:]}")

    def finish(self) -> dict:
        self.done = None
        while self.wait_for("never", 1) is not None:
            pass
        assert self.proc.wait(timeout=60) == 0, self.proc.stderr.read()[-3000:]
        assert self.done is not None
        return json.loads(self.done.split(" ", 1)[1])


@pytest.mark.slow
def test_ten_kills_at_random_moments_end_as_the_uninterrupted_run(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    # The uninterrupted run, in this process (the children inherit its XLA flags) and without
    # checkpoints, which change nothing the run computes.
    uninterrupted = driver.run([Config.from_dict(SMALL)], progress=False, tensorboard=False)
    reference = {k: [float(x) for x in uninterrupted.metrics[k][0]] for k in ("env_steps", "eval_return", "q_mean")}

    run_dir, rng = tmp_path / "killed", random.Random(0)
    program = driver.prepare([Config.from_dict(SMALL)])
    kills, inside_writes, left_partial = 0, 0, 0
    while kills < 10:
        in_write = kills % 2 == 1  # every other kill inside a checkpoint write, the rest between chunks
        child = Child(script, run_dir, 0.15, hang_at=rng.randint(1, 3) if in_write else 0)
        line = child.wait_for("INWRITE" if in_write else "CHUNK", 1 if in_write else rng.randint(1, 4))
        if line is None:  # it finished before this kill: the run is complete
            break
        if not in_write:
            time.sleep(rng.uniform(0.0, 0.15))  # anywhere in the next chunk, its writes included
        child.proc.send_signal(signal.SIGKILL)
        child.proc.wait(timeout=60)
        kills += 1
        inside_writes += in_write
        ckpt = run_dir / checkpointing.CHECKPOINTS
        left_partial += ckpt.is_dir() and any(".orbax-checkpoint-tmp" in p.name for p in ckpt.iterdir())
        if checkpointing.all_steps(run_dir):  # what a kill leaves is readable: the newest complete checkpoint
            state, _ = checkpointing.load(run_dir, program.abstract_state())
            assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(state) if np.issubdtype(x.dtype, np.floating))
    assert kills == 10 and inside_writes == 5 and left_partial >= 1
    result = Child(script, run_dir, 0.0).finish()
    # Every evaluation, step count and Q estimate of the killed-and-resumed run is the
    # uninterrupted run's, bit for bit: no chunk lost, none repeated.
    assert result == reference
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + SMALL["total_steps"] // SMALL["eval_every"]
    summary = {"kills": kills, "inside_checkpoint_writes": inside_writes, "left_a_partial_write": left_partial,
               "evaluations_differing": sum(a != b for a, b in zip(result["eval_return"], reference["eval_return"]))}
    print("soak:", json.dumps(summary))


def _config() -> Config:
    return Config.from_dict({**SMALL, "total_steps": 400})


def _evaluations(result) -> list[float]:
    return [float(x) for x in result.metrics["eval_return"][0]]


@pytest.fixture(scope="module")
def uninterrupted():
    """The evaluations of ``_config()``'s run without a fault (and without checkpoints)."""
    return _evaluations(driver.run([_config()], progress=False))


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES], ids=["no-space-left", "permission-denied"])
def test_a_failed_write_stops_the_run_with_one_error_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, code,
                                                                                      uninterrupted):
    config, reference = _config(), uninterrupted
    real_save, calls = checkpointing.Checkpointer.save, []

    def failing_save(self, state, meta):
        calls.append(int(state.env_steps))
        if len(calls) == 3:
            raise OSError(code, os.strerror(code), str(self.directory / str(int(state.env_steps))))
        return real_save(self, state, meta)

    monkeypatch.setattr(checkpointing.Checkpointer, "save", failing_save)
    run_dir = tmp_path / "run"
    with pytest.raises(driver.RunWriteError) as stopped:
        driver.run([config], run_dir=run_dir, progress=False, tensorboard=False)
    message = str(stopped.value)
    assert "\n" not in message and os.strerror(code) in message and "after 120 env steps" in message
    good = run_dir / checkpointing.CHECKPOINTS / "80"
    assert str(good) in message
    # The last good checkpoint loads, and the run resumed from it ends as the uninterrupted one.
    program = driver.prepare([config])
    state, meta = checkpointing.load(run_dir, program.abstract_state())
    assert int(state.env_steps) == 80 and len(meta["metrics"]["eval_return"]) == 2
    monkeypatch.setattr(checkpointing.Checkpointer, "save", real_save)
    assert _evaluations(driver.run([config], run_dir=run_dir, resume=True, progress=False)) == reference


def test_a_truncated_newest_checkpoint_is_skipped_for_the_one_before(tmp_path, capsys, uninterrupted):
    config, reference = _config(), uninterrupted
    run_dir = tmp_path / "run"
    driver.run([config], run_dir=run_dir, progress=False, tensorboard=False, max_chunks=4)
    steps = checkpointing.all_steps(run_dir)
    assert steps == [120, 160]
    newest = run_dir / checkpointing.CHECKPOINTS / "160"
    biggest = max((p for p in newest.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    biggest.write_bytes(biggest.read_bytes()[: biggest.stat().st_size // 3])  # cut short, as by a kill mid-write
    capsys.readouterr()
    result = driver.run([config], run_dir=run_dir, resume=True, progress=False, tensorboard=False)
    lines = [line for line in capsys.readouterr().err.splitlines() if "resuming from the one before it" in line]
    assert len(lines) == 1 and "160" in lines[0] and "(120 env steps)" in lines[0]
    assert _evaluations(result) == reference
