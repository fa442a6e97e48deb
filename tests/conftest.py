import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

# Tests run on the CPU with deterministic float32 matmuls.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Offscreen MuJoCo rendering (tests/test_use.py), set before any test module imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")

# Most of the suite's time is compiling programs that then run a few steps, so XLA's CPU backend
# compiles for speed of compiling:
# * LLVM at -O0 (--xla_backend_optimization_level=0): the same programs in less optimised machine
#   code. On 2 cores the suite took 924 s instead of 1,144 s.
# * the older LLVM IR emitters for fusions instead of the MLIR fusion emitters
#   (--xla_cpu_use_fusion_emitters=false): the maze chunk of tests/test_faults.py and MJX hopper's
#   locomotion chunk compile 1.4-2.4x faster at -O0 (python -m experiments.compile_time;
#   docs/results/runtime.md).
# Results may differ from the default flags' in the last bits, and the learning tests ran 1.2-2.5x
# slower, so those train at XLA's defaults in a fresh process (the `optimised` fixture below).
# Workers and the subprocesses tests start inherit the flags; an XLA_FLAGS of yours that sets
# either is kept as it is.
_SUITE_FLAGS = {"xla_backend_optimization_level": "--xla_backend_optimization_level=0",
                "xla_cpu_use_fusion_emitters": "--xla_cpu_use_fusion_emitters=false"}
_ADDED = [flag for name, flag in _SUITE_FLAGS.items() if name not in os.environ.get("XLA_FLAGS", "")]
if _ADDED:
    os.environ["XLA_FLAGS"] = " ".join([os.environ.get("XLA_FLAGS", ""), *_ADDED]).strip()
    os.environ["ZOSPI_TESTS_ADDED_FLAGS"] = " ".join(_ADDED)  # so that workers know which flags are the suite's

# One persistent compilation cache for the whole run, shared by both xdist workers and by every
# subprocess a test starts (they inherit the environment): many tests build the same programs
# (the same trainer at the same tiny sizes, the same MJX env step, a script run twice), and on 2
# cores compiling them is most of the suite's time. The cache is keyed by the program, the
# compiler options and the jax version, so a hit runs the executable a fresh compile would give.
# The controller process (imported first, before xdist starts the workers) makes a new empty
# folder, so every run, CI's included, starts cold; set JAX_COMPILATION_CACHE_DIR yourself to
# keep one between runs. A size cap turns on jax's file lock, so the two workers never read an
# entry while the other is writing it.
# Without filelock (installed by the `test` extra) the cache stays off: jax rejects a size cap
# without it, and unlocked entries could be read half-written.
try:
    import filelock  # noqa: F401
except ImportError:
    filelock = None
_OWN_CACHE = filelock is not None and "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="zospi-tests-jax-cache-")
if filelock is not None:
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(8 << 30))


def pytest_unconfigure(config):
    # Only the process that made the folder removes it, after the workers are done.
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


@pytest.fixture
def optimised():
    """Runs a Python snippet in a fresh process with XLA's default CPU compiler flags (without the
    suite's, above) and returns the JSON it prints last. For the learning tests, whose time is
    running, not compiling: at the suite's -O0 the ZOSPI one ran 2.3x slower alone (115 s against
    49 s). Flags you set yourself are kept."""
    def run(code: str):
        env = dict(os.environ)
        added = env.pop("ZOSPI_TESTS_ADDED_FLAGS", "").split()
        env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split() if f not in added)
        done = subprocess.run([sys.executable, "-c", code], env=env, cwd=Path(__file__).parent.parent,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-4000:]
        return json.loads(done.stdout.strip().splitlines()[-1])
    return run


@pytest.fixture
def chunk_traced_once():
    """For a config, returns its trainer's `train_chunk` jitted so that a second trace fails the test,
    with the initial state and hyperparameters: `chunk, state, hp = chunk_traced_once(config)`."""
    import chex
    import jax

    from zospi_jax.trainer import make_trainer

    def build(config):
        trainer = make_trainer(config)
        hp = config.hyperparams()
        chex.clear_trace_counter()
        chunk = jax.jit(chex.assert_max_traces(trainer.train_chunk, n=1))
        return chunk, trainer.init(jax.random.PRNGKey(0), hp), hp
    return build


SLOW_TESTS = Path(__file__).with_name("slow_tests.txt")
"""The tests the quick tier leaves out (one ``file::function`` a line)."""


def slow_test_seconds() -> dict[str, float]:
    """``slow_tests.txt``: each test's name and the seconds it took in a full run (0 where none is given)."""
    rows = [line.split() for line in SLOW_TESTS.read_text().splitlines() if line.strip() and not line.startswith("#")]
    return {row[0]: float(row[1]) if len(row) > 1 else 0.0 for row in rows}


def slow_test_names() -> set[str]:
    return set(slow_test_seconds())


def pytest_collection_modifyitems(config, items):
    """Marks the tests of ``slow_tests.txt`` slow (``pytest -m "not slow"``: the quick tier), and
    orders the files by their slow tests' seconds, the longest first, each file's tests in their
    own order: xdist hands out tests in this order, so that a long test does not start last and
    keep one worker busy while the other idles (a file stays together, so its module fixtures are
    built once per worker)."""
    seconds = slow_test_seconds()
    for item in items:
        if item.nodeid.split("[")[0] in seconds:
            item.add_marker(pytest.mark.slow)
    weight: dict[str, float] = {}
    for name, s in seconds.items():
        weight[name.split("::")[0]] = max(weight.get(name.split("::")[0], 0.0), s)
    items.sort(key=lambda item: -weight.get(item.nodeid.split("::")[0], 0.0))  # stable: each file in its order
