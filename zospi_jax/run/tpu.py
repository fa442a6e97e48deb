"""``zospi bench --tpu``: a training config compiled on this machine for TPU chips it does not have.

libtpu (``pip install 'zospi-jax[tpu]'``) compiles for a TPU topology with no TPU attached:
``jax.experimental.topologies.get_topology_desc`` gives compile-only devices, and a program
lowered on ``jax.ShapeDtypeStruct``s placed there compiles into an executable that cannot run
but reports what XLA's TPU compiler expects of it (``memory_analysis``, ``cost_analysis``).

For ``config`` (and each algorithm of ``against``) ``bench_tpu`` compiles:

* the training chunk, through the same ``driver.prepare`` that places a population on local
  devices: its compile time, the memory of each chip (arguments, outputs, temporaries, less what
  donation aliases) against the chip's HBM, and the collectives in the compiled program;
* the parts that ``zospi bench`` times (``bench.time_parts``), each as a program of ONE
  iteration, because XLA's cost analysis counts a loop body once whatever its trip count (a
  scan of 10 matmuls reports the flops of one): ``collect`` (one vectorised env step, as the
  CPU bench's collect: warm-up actions, no learning; plus the reset pool's redraw divided by
  ``reset_refresh``), ``update`` (one gradient update; the schedule's ``lax.cond``s are fixed by
  compiling one program per position in the actor/target period and averaging them, since the
  cost analysis charges a conditional its costliest branch) and, for zeroth-order algorithms,
  ``scoring`` (the actor loss alone, forward, on one replay batch). ``learn`` is
  ``updates_per_step`` updates and ``step`` is ``collect + learn``: sums of compiled figures.

Every time here is XLA's estimate (``optimal_seconds``) for hardware that was not run; the
report says so in its table and JSON. Loops that remain inside a part are counted once: MJX's
solver iterations inside ``collect`` and ZOSPI's ``zo_search`` refinement steps, so those
estimates are lower bounds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import math
import os
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
from jax.experimental.layout import Format, Layout

from zospi_jax.config import Config, ConfigError

INSTALL = "pip install 'zospi-jax[tpu]'"
"""What adds libtpu (the ``tpu`` extra pins the version that jax's own ``jax[tpu]`` extra pins)."""


@dataclass(frozen=True)
class Generation:
    """A TPU generation as the compile-only topologies list it, with its published figures."""

    name: str
    dims: int
    """2 for the two-dimensional slices (v5e, v6e: ``v5e:2x4``), 3 for the others (``v4:2x2x2``)."""
    peak_bf16_tflops: float
    """Published peak per chip, bfloat16."""
    hbm_gib: float
    """Published HBM per chip."""
    devices_per_chip: int
    """Devices the compile-only topology lists per chip (v4: one per TensorCore)."""
    chips_per_host: int
    """Chips of one host (one TPU VM) in the multi-host slices."""


GENERATIONS = {
    "v4": Generation("v4", 3, 275.0, 32.0, 2, 4),
    "v5e": Generation("v5e", 2, 197.0, 16.0, 1, 4),
    "v5p": Generation("v5p", 3, 459.0, 95.0, 1, 4),
    "v6e": Generation("v6e", 2, 918.0, 32.0, 1, 4),
}
"""The generations ``--tpu`` knows; published figures from cloud.google.com/tpu/docs/<generation>."""
EXAMPLES = "v5e:2x2, v5e:2x4 (one 8-chip host), v5e:4x4, v4:2x2x2, v6e:2x4"


class TpuError(ConfigError):
    """libtpu is missing or the topology is unknown: one line, raised before anything compiles."""


@dataclass
class Target:
    """The compile-only devices of one TPU topology."""

    topology: str
    generation: Generation
    devices: list
    hosts: int
    device_kind: str
    hbm_bytes: int
    hbm_source: str

    @property
    def chip(self) -> Any:
        return self.devices[0]


def _check_libtpu() -> None:
    if importlib.util.find_spec("libtpu") is None:
        raise TpuError(f"compiling for a TPU needs libtpu, which is not installed: {INSTALL} "
                       f"(or pip install \"jax[tpu]=={jax.__version__}\")")


def _parse(name: str) -> tuple[Generation, str, tuple[int, ...]]:
    known = f"known generations: {', '.join(GENERATIONS)}; or a topology such as {EXAMPLES}"
    gen_name, _, shape = name.strip().partition(":")
    generation = GENERATIONS.get(gen_name.lower())
    if generation is None:
        raise TpuError(f"unknown TPU {name!r}; {known}")
    if not shape:  # one chip
        shape = "x".join(["1"] * generation.dims)
    if not re.fullmatch(r"[1-9][0-9]*(x[1-9][0-9]*)+", shape) or shape.count("x") + 1 != generation.dims:
        raise TpuError(f"unknown TPU topology {name!r}: a {generation.name} slice has {generation.dims} "
                       f"dimensions ({'x'.join(['N'] * generation.dims)}); {known}")
    return generation, f"{generation.name}:{shape}", tuple(int(n) for n in shape.split("x"))


def host_bounds(generation: Generation, shape: tuple[int, ...]) -> tuple[int, int, int]:
    """Chips per host of a slice, as TPU VMs have them: a slice of up to 8 chips of a 2-D
    generation (v5e, v6e: 1x1, 2x2, 2x4) is one host; larger slices and the 3-D generations are
    hosts of ``chips_per_host`` (2x2x1) chips; a slice smaller than a host is one host."""
    dims = tuple(shape) + (1,) * (3 - len(shape))
    if generation.dims == 2 and math.prod(dims) <= 8:
        return dims
    default = (2, 2, 1)
    if all(d <= b for d, b in zip(dims, default)):
        return dims
    return default


@contextlib.contextmanager
def _quiet_stderr():
    """libtpu's first initialisation warns on stderr, from C++, that it finds no TPU VM metadata
    (no accelerator type, no worker hostnames), which is the point of compiling here."""
    saved = os.dup(2)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


_TARGETS: dict[str, Target] = {}


def resolve(name: str) -> Target:
    """The compile-only devices of ``name`` (a generation, one chip, or a topology ``gen:AxB[xC]``).

    Raises:
        TpuError: libtpu is missing, or ``name`` is no topology it knows (the message lists them).
    """
    generation, topology, shape = _parse(name)
    _check_libtpu()
    if topology in _TARGETS:
        return _TARGETS[topology]
    from jax.experimental import topologies

    # libtpu locks /tmp/libtpu_lockfile so that one process owns a TPU; compiling owns none, and
    # two processes (pytest's workers, a bench beside a script) compile side by side.
    os.environ.setdefault("ALLOW_MULTIPLE_LIBTPU_LOAD", "1")
    try:
        with _quiet_stderr():
            desc = topologies.get_topology_desc(topology, "tpu",
                                                chips_per_host_bounds=host_bounds(generation, shape))
    except Exception as err:  # libtpu's own message, e.g. a shape it has no slice of
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise TpuError(f"libtpu cannot build the TPU topology {topology!r} ({first}); "
                       f"known generations: {', '.join(GENERATIONS)}; topologies such as {EXAMPLES}") from None
    devices = list(desc.devices)
    hbm, source = _compiler_hbm(devices[0], generation)
    target = Target(topology, generation, devices, len({d.process_index for d in devices}), devices[0].device_kind,
                    hbm, source)
    _TARGETS[topology] = target
    return target


def _compiler_hbm(device, generation: Generation) -> tuple[int, str]:
    """The HBM the compiler allows one device: read from its out-of-memory message for a program
    far larger than any chip (a compile of about a second), else the published figure."""
    big = jax.ShapeDtypeStruct((2**36,), jnp.float32, sharding=jax.sharding.SingleDeviceSharding(device))
    try:
        jax.jit(lambda a: (a * 2, a + 1)).lower(big).compile()
    except Exception as err:
        found = re.search(r"exceeds available HBM \(([0-9.]+)G\)", str(err))
        if found:
            return int(float(found.group(1)) * 2**30), "the TPU compiler's limit"
    return int(generation.hbm_gib / generation.devices_per_chip * 2**30), "published"


# --- compiled figures ---------------------------------------------------------------------------
COLLECTIVES = ("all-reduce", "all-gather", "reduce-scatter", "all-to-all", "collective-permute")


@dataclass
class Compiled:
    """What XLA's TPU compiler says about one program (times: estimates)."""

    compile_s: float
    flops: float
    bytes_accessed: float
    estimated_s: float
    """XLA's estimate (``cost_analysis()['optimal_seconds']``), loop bodies counted once; nan
    where the cost model gives none (``usable_estimate``)."""
    argument_bytes: int
    output_bytes: int
    alias_bytes: int
    temp_bytes: int
    code_bytes: int
    collectives: dict[str, int]

    @property
    def peak_bytes(self) -> int:
        """Bytes live on one device while it runs: arguments, outputs not aliased to a donated
        argument, temporaries and the program itself."""
        return self.argument_bytes + self.output_bytes - self.alias_bytes + self.temp_bytes + self.code_bytes


def usable_estimate(optimal_seconds: Any) -> float:
    """XLA's time estimate as seconds, or nan where the cost model gives none: a missing, non-finite,
    zero or negative ``optimal_seconds``. The TPU cost model returns a negative figure, about -1 s
    for each, for programs holding custom calls it cannot cost: MJX's Newton solver (the brax
    tasks' own setting) compiles to Cholesky and triangular-inverse custom calls (-8.37 s for
    hopper's physics step), and 8 members of the default job stacked on one chip read their replay
    buffer through two ConcatBitcast custom calls (-2.0 s for an update): docs/results/tpu.md. Such
    a figure is no time at all, and every rate derived from it is left out (printed n/a)."""
    try:
        value = float(optimal_seconds)
    except (TypeError, ValueError):
        return float("nan")
    return value if math.isfinite(value) and value > 0 else float("nan")


def compile_for(jitted: Any, *args: Any, clock: Callable[[], float] = time.perf_counter) -> Compiled:
    """Lowers and compiles ``jitted`` on abstract ``args`` (placed on compile-only devices)."""
    start = clock()
    compiled = jitted.lower(*args).compile()
    seconds = clock() - start
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    memory = compiled.memory_analysis()
    text = compiled.as_text()
    counts = {op: len(re.findall(rf"= \S+ {op}(?:-start)?\(", text)) for op in COLLECTIVES}
    return Compiled(seconds, float(cost.get("flops", 0.0)), float(cost.get("bytes accessed", 0.0)),
                    usable_estimate(cost.get("optimal_seconds")), int(memory.argument_size_in_bytes),
                    int(memory.output_size_in_bytes), int(memory.alias_size_in_bytes),
                    int(memory.temp_size_in_bytes), int(memory.generated_code_size_in_bytes),
                    {k: v for k, v in counts.items() if v})


def _abstract(tree: Any, sharding: Any) -> Any:
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)


# --- the report ---------------------------------------------------------------------------------
@dataclass
class PartEstimate:
    """One part per vectorised iteration of the members on one chip (XLA's estimates)."""

    compile_s: float
    """Seconds to compile its programs here."""
    flops: float
    bytes_accessed: float
    estimated_s: float
    how: str
    """How the figure was made from compiled programs."""


@dataclass
class TpuCost:
    """One algorithm compiled for a TPU target."""

    algo: str
    chunk: Compiled
    """The training chunk of the whole population over the target's chips (per-chip memory)."""
    members_per_chip: int
    parts: dict[str, PartEstimate]
    state_bytes: int
    """One member's training state."""
    hbm_bytes: int

    @property
    def member_bytes(self) -> int:
        """One member's share of a chip's peak while the chunk runs."""
        return self.chunk.peak_bytes // self.members_per_chip

    @property
    def fits(self) -> bool:
        return self.chunk.peak_bytes <= self.hbm_bytes

    @property
    def largest_population_per_chip(self) -> int:
        """Estimate: the chip's HBM over one member's share (the program itself counted once)."""
        per_member = (self.chunk.peak_bytes - self.chunk.code_bytes) / self.members_per_chip
        return int((self.hbm_bytes - self.chunk.code_bytes) // per_member)

    @property
    def step_s(self) -> float:
        return self.parts["step"].estimated_s

    def steps_per_s_per_chip(self, num_envs: int) -> float:
        return num_envs * self.members_per_chip / self.step_s

    def updates_per_s_per_chip(self, updates_per_step: int) -> float:
        return updates_per_step * self.members_per_chip / self.step_s


@dataclass
class TpuReport:
    config: Config
    target: Target
    population: int
    rows: list[TpuCost] = field(default_factory=list)

    def ratios(self) -> dict[str, float]:
        """Estimated step time over the first algorithm's."""
        first = self.rows[0].step_s
        return {r.algo: r.step_s / first for r in self.rows}

    def table(self) -> str:
        t, c = self.target, self.config
        chips = min(self.population, len(t.devices))
        lines = [f"TPU {t.topology} ({t.device_kind}; {len(t.devices)} devices on {t.hosts} host(s)); population "
                 f"{self.population} on {chips} chip(s). Compiled here; every time, rate and population below is "
                 "XLA's ESTIMATE for hardware that did not run it.",
                 f"{'algo':<10} {'part':<8} {'compile s':>9} {'GFLOP':>9} {'MB accessed':>11} {'est. ms':>9}  how"]
        for r in self.rows:
            for name, p in r.parts.items():
                lines.append(f"{r.algo:<10} {name:<8} {p.compile_s:>9.1f} {p.flops / 1e9:>9.3f} "
                             f"{p.bytes_accessed / 1e6:>11.2f} {_est(1e3 * p.estimated_s, '9.4f')}  {p.how}")
        lines.append(f"{'algo':<10} {'chunk compile s':>15} {'HBM per chip':>14} {'per member':>11} {'fits':>4} "
                     f"{'est. largest pop/chip':>21} {'est. env steps/s/chip':>21} {'est. updates/s/chip':>19} "
                     f"{'est. x first':>12}  collectives")
        ratios = self.ratios()
        for r in self.rows:
            coll = ", ".join(f"{k} x{v}" for k, v in r.chunk.collectives.items()) or "none"
            lines.append(f"{r.algo:<10} {r.chunk.compile_s:>15.1f} "
                         f"{_gib(r.chunk.peak_bytes) + ' of ' + _gib(r.hbm_bytes, 3):>14} {_mib(r.member_bytes):>11} "
                         f"{'yes' if r.fits else 'NO':>4} {r.largest_population_per_chip:>21} "
                         f"{_est(r.steps_per_s_per_chip(c.num_envs), '21.0f')} "
                         f"{_est(r.updates_per_s_per_chip(c.updates_per_step), '19.0f')} "
                         f"{_est(ratios[r.algo], '12.2f')}  {coll}")
        if any(math.isnan(p.estimated_s) for r in self.rows for p in r.parts.values()):
            lines.append(NO_ESTIMATE)
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        c, t = self.config, self.target
        rows = []
        for r in self.rows:
            rows.append({
                "algo": r.algo,
                "chunk": {**dataclasses.asdict(r.chunk), "peak_bytes_per_chip": r.chunk.peak_bytes},
                "members_per_chip": r.members_per_chip, "state_bytes_per_member": r.state_bytes,
                "hbm_bytes": r.hbm_bytes, "fits": r.fits, "member_bytes": r.member_bytes,
                "parts_estimate": {k: dataclasses.asdict(p) for k, p in r.parts.items()},
                "largest_population_per_chip_estimate": r.largest_population_per_chip,
                "env_steps_per_s_per_chip_estimate": r.steps_per_s_per_chip(c.num_envs),
                "updates_per_s_per_chip_estimate": r.updates_per_s_per_chip(c.updates_per_step),
                "step_over_first_estimate": self.ratios()[r.algo],
            })
        rows = none_for_nan(rows)
        return {"kind": "XLA TPU compiler estimates (compiled on this machine, not run on a TPU)",
                "config": c.to_dict(), "population": self.population,
                "target": {"topology": t.topology, "generation": t.generation.name, "device_kind": t.device_kind,
                           "devices": len(t.devices), "hosts": t.hosts, "hbm_bytes": t.hbm_bytes,
                           "hbm_source": t.hbm_source, "published_peak_bf16_tflops_per_chip":
                               t.generation.peak_bf16_tflops},
                "rows": rows}


NO_ESTIMATE = ("n/a = XLA's cost model gave no time for that program (a negative or missing optimal_seconds: it "
               "holds custom calls the model cannot cost, such as the Cholesky of MJX's Newton solver, where "
               "--mjx-solver cg --mjx-jacobian sparse avoids them, or the ConcatBitcast of several members' replay "
               "buffers on one chip); the rates that need it are left out.")


def _est(value: float, spec: str) -> str:
    """An estimate in its column, or n/a where there is none."""
    width = int(spec.split(".")[0])
    return f"{'n/a':>{width}}" if math.isnan(value) else f"{value:>{spec}}"


def none_for_nan(value: Any) -> Any:
    """JSON has no nan: a missing estimate is null."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: none_for_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [none_for_nan(v) for v in value]
    return value


def _gib(n: float, digits: int = 2) -> str:
    return f"{n / 2**30:.{digits}g} GiB" if n >= 2**30 / 10 else f"{n / 2**20:.3g} MiB"


def _mib(n: float) -> str:
    return f"{n / 2**20:.1f} MiB"


# --- the programs ---------------------------------------------------------------------------------
def compile_chunk(configs: Sequence[Config], target: Target, *, env: Any = None,
                  clock: Callable[[], float] = time.perf_counter) -> Compiled:
    """The members' training chunk as ``driver.run`` would compile it, over the target's chips."""
    from zospi_jax.run import driver

    program = driver.prepare(configs, devices=target.devices, env=env, abstract=True)
    shapes = program.abstract_state() if not program.population else jax.eval_shape(program.init, program.keys,
                                                                                    program.hp)
    sharding = program.state_sharding
    if isinstance(sharding, jax.sharding.Sharding):
        state = _abstract(shapes, sharding)
    else:
        state = jax.tree.map(lambda x, s: None if x is None else jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s),
                             shapes, sharding, is_leaf=lambda x: x is None)
    return compile_for(program.chunk, state, program.hp, clock=clock)


def estimate_parts(config: Config, target: Target, *, members: int = 1, env: Any = None, loop_layouts: bool = True,
                   clock: Callable[[], float] = time.perf_counter) -> tuple[dict[str, PartEstimate], int]:
    """``collect``, ``update``, ``learn``, ``step`` and (zeroth-order algorithms) ``scoring`` of
    ``members`` vmapped members on one chip, each from programs of one iteration (module
    docstring); also one member's state bytes. ``loop_layouts=False`` compiles them with the
    default argument layouts instead (what the figures were before they were held to the loop's)."""
    from zospi_jax.core.replay import make_replay
    from zospi_jax.trainer import make_trainer, trainer_population_axes
    from zospi_jax.run.population import _tree_bytes

    chip = jax.sharding.SingleDeviceSharding(target.chip)
    learning = make_trainer(config, env)
    acting = make_trainer(config.replace(start_steps=10**9), env)
    hp = config.hyperparams()
    keys = jax.ShapeDtypeStruct((members, 2), jnp.uint32)
    axes = trainer_population_axes(learning, hp)
    state = jax.eval_shape(jax.vmap(learning.init, in_axes=(0, None), out_axes=axes), keys, hp)
    state_bytes = _tree_bytes(state) // members
    args = (_abstract(state, chip), _abstract(keys, chip), _abstract(hp, chip))
    replay = make_replay(learning.config)

    # The state is donated and its layouts left to the compiler, as a loop carries it: with the
    # default (compact) layouts the program would also convert the replay buffer to the tiled
    # layout the TPU computes in and back, which the training chunk does once per chunk, not per
    # iteration (about three quarters of the bytes of a default-job update).
    auto = jax.tree.map(lambda _: Format(Layout.AUTO, chip), state) if loop_layouts else chip

    def program(body):
        return jax.jit(jax.vmap(body, in_axes=(axes, 0, None), out_axes=axes), donate_argnums=0,
                       in_shardings=(auto, chip, chip), out_shardings=auto)

    def pinned(s, **counters):
        """The counters as constants, so that XLA folds the schedule's conds to the branch taken."""
        return s.replace(**{k: jnp.asarray(v, getattr(s, k).dtype) for k, v in counters.items()})

    def collect(s, k, hp):
        return acting.iterate(pinned(s, env_steps=0), hp, 1)[0]

    def redraw(s, k, hp):
        return s.replace(reset_pool=learning.redraw_pool(k, s.reset_pool))

    def update_at(i):
        def update(s, k, hp):
            return learning.update(pinned(s, update_steps=i), k, hp)[0]
        return update

    def score(s, k, hp):
        k_sample, k_loss = jax.random.split(k)
        obs = replay.sample(s.replay, k_sample).experience.obs
        loss, _ = actor_loss(s.actor_params, s.view(), obs, k_loss, hp)
        return s.replace(episode_return=s.episode_return + loss)

    def part(programs, weights, how):
        compiled = [compile_for(program(p), *args, clock=clock) for p in programs]
        return PartEstimate(sum(c.compile_s for c in compiled),
                            sum(w * c.flops for w, c in zip(weights, compiled)),
                            sum(w * c.bytes_accessed for w, c in zip(weights, compiled)),
                            sum(w * c.estimated_s for w, c in zip(weights, compiled)), how)

    refresh = config.reset_refresh
    parts = {"collect": part([collect, redraw], [1.0, 1.0 / refresh if refresh > 1 else 0.0],
                             f"1 env step (warm-up actions) + pool redraw / {refresh}" if refresh > 1 else
                             "1 env step (warm-up actions, redraw every step)")}
    period = math.lcm(learning.schedule.actor_every, learning.schedule.target_every)
    parts["update"] = part([update_at(i) for i in range(period)], [1.0 / period] * period,
                           f"1 update, mean of the {period} positions of the actor/target period")
    u = config.updates_per_step
    parts["learn"] = PartEstimate(0.0, u * parts["update"].flops, u * parts["update"].bytes_accessed,
                                  u * parts["update"].estimated_s, f"{u} x update")
    parts["step"] = PartEstimate(0.0, parts["collect"].flops + parts["learn"].flops,
                                 parts["collect"].bytes_accessed + parts["learn"].bytes_accessed,
                                 parts["collect"].estimated_s + parts["learn"].estimated_s, "collect + learn")
    if learning.algorithm.scored_actions(config) > 1:
        actor_loss = learning.algorithm.make_actor_loss(learning.nets, learning.config)
        one = part([score], [1.0], "actor loss alone, forward, 1 batch")
        parts["scoring"] = dataclasses.replace(one, flops=u * one.flops, bytes_accessed=u * one.bytes_accessed,
                                               estimated_s=u * one.estimated_s, how=f"{u} x {one.how}")
    return parts, state_bytes


def bench_tpu(config: Config, tpu: str, *, env: Any = None, population: int = 1, against: Sequence[str] = (),
              clock: Callable[[], float] = time.perf_counter,
              say: Callable[[str], None] = lambda _: None) -> TpuReport:
    """Compiles ``config`` (and the same config with each of ``against``) for the TPU ``tpu``.

    Args:
        config: the training config (as ``train`` takes it).
        tpu: a generation (``v5e``: one chip) or a topology (``v5e:2x4``); ``GENERATIONS``.
        env: a brax ``Env`` object, as ``train(config, env=...)`` takes it.
        population: members, sharded over the topology's chips as ``train_population`` shards them.
        against: other registered algorithms on the same config.
        clock: seconds now, for the compile times.
        say: called with a line before each compile (progress).

    Returns:
        A ``TpuReport`` of XLA's estimates: ``table()``, ``ratios()``, ``to_dict()``.

    Raises:
        TpuError: libtpu is missing or ``tpu`` is no known topology (before anything compiles).
    """
    variants = [config] + [config.replace(algo=algo) for algo in against]
    target = resolve(tpu)
    chips = min(population, len(target.devices))
    per_chip = math.ceil(population / chips)
    report = TpuReport(config, target, population)
    for variant in variants:
        precision = variant.matmul_precision
        with contextlib.nullcontext() if precision == "default" else jax.default_matmul_precision(precision):
            say(f"{variant.algo}: compiling the training chunk for {target.topology} ({population} member(s))")
            members = [variant.replace(seed=variant.seed + i) for i in range(population)]
            chunk = compile_chunk(members, target, env=env, clock=clock)
            say(f"{variant.algo}: compiling one-iteration parts ({per_chip} member(s) on one chip)")
            parts, state_bytes = estimate_parts(variant, target, members=per_chip, env=env, clock=clock)
        report.rows.append(TpuCost(variant.algo, chunk, per_chip, parts, state_bytes, target.hbm_bytes))
    return report
