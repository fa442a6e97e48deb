"""``zospi bench`` and ``zospi_jax.bench(config)``: what one training config costs on this machine.

For the exact training program of ``config`` (and, side by side in the same process, the same
config with each algorithm of ``against``) it measures:

* the compile time of the training chunk (``make_trainer(config).train_chunk``, vmapped over the
  population when there is one);
* per vectorised iteration, the whole step and its two parts, each timed as its own compiled
  ``lax.scan`` of ``iterations`` iterations on a state whose replay already holds a batch:
  ``step`` (collect then learn), ``collect`` (acting, env step, auto-reset, replay insert: the
  same program with learning switched off) and ``learn`` (the step's own learning stage alone:
  its ``updates_per_step`` updates); for an algorithm with a zeroth-order step, ``scoring`` (its
  actor loss alone, forward, on as many batches as the updates);
* env steps/s and updates/s per agent and for the population;
* the memory: the device's peak where the backend reports one (GPUs, TPUs), else the
  ``population.estimate_memory`` figure, beside the device's capacity.

Timings are the best of ``repeats`` calls after a warm-up call, the parts of one config
interleaved (``best_times``), measured with ``clock`` (a fake one in tests). The scripts in ``experiments/`` (``bench_updates``, ``bench``, ``bench_population``) time
through ``best_time``, ``time_parts`` and ``measure_algo``. Nothing here writes a file; ``zospi bench
--out FILE`` writes the report as JSON with its provenance.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import jax
import jax.numpy as jnp

from zospi_jax.config import Config
from zospi_jax.run.population import device_capacity, estimate_memory
from zospi_jax.core.replay import make_replay
from zospi_jax.trainer import make_trainer, trainer_population_axes

if TYPE_CHECKING:
    from zospi_jax.run.tpu import TpuReport

PARTS = ("step", "collect", "learn", "scoring")
"""What ``zospi bench`` reports (``scoring`` only for algorithms with a zeroth-order step)."""
ALL_PARTS = PARTS + ("sampling", "updates")
"""``updates``: the ``updates_per_step`` updates as a scan of their own (outside the step's learning
stage, with every update's outputs kept); ``sampling``: replay sampling alone."""


@dataclass
class AlgoCost:
    """One algorithm's figures (seconds per vectorised iteration of the whole population)."""

    algo: str
    compile_s: float
    seconds: dict[str, float]
    """Per iteration: ``step``, ``collect``, ``learn`` and, for zeroth-order algorithms, ``scoring``."""
    env_steps_per_s: float
    """Of the whole population."""
    updates_per_s: float
    """Of the whole population."""
    population: int
    memory_bytes: int
    memory_source: str
    capacity_bytes: int
    capacity_source: str

    @property
    def env_steps_per_s_per_agent(self) -> float:
        return self.env_steps_per_s / self.population

    @property
    def updates_per_s_per_agent(self) -> float:
        return self.updates_per_s / self.population

    @property
    def scoring_share(self) -> float | None:
        """The zeroth-order scoring pass, timed alone, over the whole step: None without one, and
        None when the scoring pass was timed above the step that contains it (a share over 100%
        says only that the machine's load or the programs' fusion moved more than the share;
        ``scoring_over_step`` says which rows, and the table marks them)."""
        if "scoring" not in self.seconds or self.scoring_over_step:
            return None
        return self.seconds["scoring"] / self.seconds["step"]

    @property
    def scoring_over_step(self) -> bool:
        """The scoring pass was timed longer than the whole step that contains it."""
        return "scoring" in self.seconds and self.seconds["scoring"] > self.seconds["step"]


COLUMNS = """
columns: compile s = tracing and compiling the training chunk; step ms = one vectorised iteration
(collect then learn) of the whole population; collect ms = the same iteration with learning off;
learn ms = the step's learning stage alone (its updates_per_step updates); env steps/s = of the
population ({population} member(s)), from step ms, and updates/s = likewise; per agent = env
steps/s and updates/s of one member; scoring = the zeroth-order scoring pass (the actor loss forward, as many
batches as updates) timed alone, as a share of step ms; vs first = step ms over the first row's;
memory = the device's peak, or the estimate, of its capacity. Each part is its own compiled scan
of {iterations} iterations from the same state; the parts are timed interleaved (every repeat
times each part once, in turn) and the best repeat of each counts, after a warm-up. Compiled alone,
a part may fuse differently than inside the step, so parts need not add up to the step exactly.
"""

SCORING_OVER_STEP = """n/a* = the scoring pass was timed above the whole step that contains it: the machine's load moved
more than the share (rerun with more --repeats on a quieter machine); no share is printed for it.
"""


@dataclass
class BenchReport:
    config: Config
    population: int
    iterations: int
    rows: list[AlgoCost] = field(default_factory=list)

    def ratios(self) -> dict[str, float]:
        """Each algorithm's step time over the first one's."""
        first = self.rows[0].seconds["step"]
        return {r.algo: r.seconds["step"] / first for r in self.rows}

    def table(self) -> str:
        ratios = self.ratios()
        lines = [f"{'algo':<10} {'compile s':>9} {'step ms':>8} {'collect ms':>10} {'learn ms':>8} "
                 f"{'env steps/s':>11} {'updates/s':>9} {'per agent':>17} {'scoring':>7} {'vs first':>8} memory"]
        for r in self.rows:
            share = "n/a*" if r.scoring_over_step else (
                f"{100 * r.scoring_share:.0f}%" if r.scoring_share is not None else "-")
            per_agent = f"{r.env_steps_per_s_per_agent:.0f} / {r.updates_per_s_per_agent:.0f}"
            lines.append(f"{r.algo:<10} {r.compile_s:>9.1f} {1e3 * r.seconds['step']:>8.2f} "
                         f"{1e3 * r.seconds['collect']:>10.2f} {1e3 * r.seconds['learn']:>8.2f} "
                         f"{r.env_steps_per_s:>11.0f} {r.updates_per_s:>9.0f} {per_agent:>17} {share:>7} "
                         f"{ratios[r.algo]:>8.2f} {r.memory_bytes / 2**30:.3g} of {r.capacity_bytes / 2**30:.3g} GiB "
                         f"({r.memory_source})")
        notes = COLUMNS.format(population=self.population, iterations=self.iterations)
        if any(r.scoring_over_step for r in self.rows):
            notes += SCORING_OVER_STEP
        return "\n".join(lines) + "\n" + notes

    def to_dict(self) -> dict[str, Any]:
        rows = [{**dataclasses.asdict(r), "env_steps_per_s_per_agent": r.env_steps_per_s_per_agent,
                 "updates_per_s_per_agent": r.updates_per_s_per_agent, "scoring_share": r.scoring_share,
                 "scoring_over_step": r.scoring_over_step, "time_over_first": self.ratios()[r.algo]} for r in self.rows]
        return {"config": self.config.to_dict(), "population": self.population, "iterations": self.iterations,
                "rows": rows}


def best_time(fn: Callable, *args: Any, repeats: int = 3, clock: Callable[[], float] = time.perf_counter) -> float:
    """Fastest of ``repeats`` timed calls of ``fn(*args)`` (each up to ``block_until_ready``) after one
    warm-up call, which compiles and fills caches: the least noisy estimate of a call's cost on a
    shared machine. Every benchmark here and in ``experiments/`` times through this function or
    through ``best_times`` (several programs, interleaved)."""
    return best_times({"call": (fn, args)}, repeats=repeats, clock=clock)["call"]


def best_times(calls: dict[str, tuple[Callable, tuple]], *, repeats: int = 3,
               clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """``best_time`` of several programs, interleaved: each is warmed up (compiled) first, then every
    repeat times each program once, in turn. A load that comes and goes on a shared machine then
    reaches every program alike, so the ratio of two parts is not the ratio of two moments."""
    for fn, args in calls.values():
        jax.block_until_ready(fn(*args))
    best = {name: float("inf") for name in calls}
    for _ in range(repeats):
        for name, (fn, args) in calls.items():
            start = clock()
            jax.block_until_ready(fn(*args))
            best[name] = min(best[name], clock() - start)
    return best


def _variant(config: Config, algo: str) -> Config:
    """``config`` run by ``algo``: the settings ``algo`` also declares are kept (``Config.replace``)."""
    return config.replace(algo=algo)


def default_parts(config: Config) -> tuple[str, ...]:
    """``step``, ``collect``, ``learn``, and ``scoring`` for an algorithm with a zeroth-order step."""
    return PARTS if config.algorithm.scored_actions(config) > 1 else PARTS[:3]


def time_parts(config: Config, *, env: Any = None, population: int = 1, iterations: int = 20, repeats: int = 2,
               parts: Sequence[str] | None = None, clock: Callable[[], float] = time.perf_counter,
               say: Callable[[str], None] = lambda _: None) -> dict[str, float]:
    """Seconds per vectorised iteration (of the whole population) of each part of ``config``'s
    training step, each its own compiled ``lax.scan`` of ``iterations`` iterations on one state
    whose replay holds a batch, timed interleaved by ``best_times``.

    Parts: ``step`` (collect then learn), ``collect`` (acting, env step, auto-reset, replay insert),
    ``learn`` (the ``updates_per_step`` updates alone), ``scoring`` (the actor loss alone, forward,
    on as many replay batches as the updates; algorithms with a zeroth-order step) and
    ``sampling`` (replay sampling alone, as many batches as the updates). ``parts`` defaults to
    ``default_parts(config)``; only the parts asked for are compiled."""
    parts = tuple(default_parts(config) if parts is None else parts)
    unknown = sorted(set(parts) - set(ALL_PARTS))
    if unknown:
        raise ValueError(f"unknown benchmark parts {unknown}; parts: {', '.join(ALL_PARTS)}")
    num_envs, batch = config.num_envs, config.batch_size
    start_steps = num_envs * -(-batch // num_envs)  # the first multiple of num_envs that holds a batch
    capacity = max(start_steps + num_envs * (3 * iterations * (repeats + 1) + 2), batch)
    timing = dict(start_steps=start_steps, buffer_size=max(capacity, min(config.replay_capacity, capacity)))
    learning = make_trainer(config.replace(**timing), env)
    hp = config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(config.seed), population)
    axes = trainer_population_axes(learning, hp)  # shared counters: conds stay conds under vmap
    state = jax.jit(jax.vmap(learning.init, in_axes=(0, None), out_axes=axes))(keys, hp)
    fill = start_steps // num_envs + 1  # past start_steps: the next iteration learns
    state = jax.jit(jax.vmap(lambda s: learning.iterate(s, hp, fill)[0], in_axes=(axes,), out_axes=axes))(state)
    replay = make_replay(learning.config)

    def scan(name, body):
        def part(s, k):
            return jax.lax.scan(body, s, jax.random.split(k, iterations))

        part.__name__ = name  # names the program in profiles, dumps and fake timers
        return jax.jit(jax.vmap(part, in_axes=(axes, 0), out_axes=(axes, 0)))

    def per_update(body):
        """``updates_per_step`` calls of ``body(state, key) -> (state, ())`` as one iteration."""
        return lambda s, k: jax.lax.scan(body, s, jax.random.split(k, config.updates_per_step))

    def step(s, _):
        return learning.iterate(s, hp, 1)

    def collect(s, _):
        return acting.iterate(s, hp, 1)

    def update(s, k):
        return learning.update(s, k, hp)

    def learn(s, k):
        """The step's own learning stage (its warm-up test, its updates, its reductions)."""
        return learning.learn(s, hp, k)[0], None

    def sample(s, k):
        batch_sum = sum(jnp.sum(x) for x in jax.tree.leaves(replay.sample(s.replay, k).experience))
        return s.replace(episode_return=s.episode_return + batch_sum), None

    def score(s, k):
        k_sample, k_loss = jax.random.split(k)
        obs = replay.sample(s.replay, k_sample).experience.obs
        loss, _ = actor_loss(s.actor_params, s.view(), obs, k_loss, hp)
        return s.replace(episode_return=s.episode_return + loss), None

    bodies = {"step": step, "collect": collect, "learn": learn, "updates": per_update(update),
              "sampling": per_update(sample), "scoring": per_update(score)}
    if "collect" in parts:
        acting = make_trainer(config.replace(**{**timing, "start_steps": 10**9}), env)
    if "scoring" in parts:
        if learning.algorithm.scored_actions(config) <= 1:
            raise ValueError(f"{config.algo} has no zeroth-order step to time (part 'scoring')")
        actor_loss = learning.algorithm.make_actor_loss(learning.nets, learning.config)
    say(f"{config.algo}: timing {', '.join(parts)} (interleaved, best of {repeats})")
    best = best_times({name: (scan(name, bodies[name]), (state, keys)) for name in parts}, repeats=repeats, clock=clock)
    return {name: best[name] / iterations for name in parts}


def compile_seconds(config: Config, *, env: Any = None, population: int = 1,
                    clock: Callable[[], float] = time.perf_counter) -> float:
    """Seconds to trace and compile ``config``'s training chunk (vmapped over ``population``)."""
    trainer = make_trainer(config, env)
    hp = config.hyperparams()
    keys = jax.random.split(jax.random.PRNGKey(config.seed), population)
    axes = trainer_population_axes(trainer, hp)
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None), out_axes=axes))(keys, hp)
    chunk = jax.jit(jax.vmap(trainer.train_chunk, in_axes=(axes, None), out_axes=(axes, 0)))
    start = clock()
    chunk.lower(state, hp).compile()
    return clock() - start


def measure_algo(config: Config, *, env: Any = None, population: int = 1, iterations: int = 20, repeats: int = 2,
                 clock: Callable[[], float] = time.perf_counter, say: Callable[[str], None] = lambda _: None) -> AlgoCost:
    """The figures of one config (see the module docstring)."""
    say(f"{config.algo}: compiling the training chunk")
    compile_s = compile_seconds(config, env=env, population=population, clock=clock)
    seconds = time_parts(config, env=env, population=population, iterations=iterations, repeats=repeats, clock=clock,
                         say=say)
    memory, source = _memory(config, population, env)
    capacity, capacity_source, _ = device_capacity(jax.local_devices()[0])
    return AlgoCost(config.algo, compile_s, seconds, config.num_envs * population / seconds["step"],
                    config.updates_per_step * population / seconds["step"], population, memory, source, capacity,
                    capacity_source)


def _memory(config: Config, population: int, env: Any) -> tuple[int, str]:
    stats = jax.local_devices()[0].memory_stats() if hasattr(jax.local_devices()[0], "memory_stats") else None
    if stats and stats.get("peak_bytes_in_use"):
        return int(stats["peak_bytes_in_use"]), "device peak"
    return estimate_memory(config, population, env=env).needed_bytes, "estimate"


def bench(config: Config, *, env: Any = None, population: int = 1, against: Sequence[str] = (), iterations: int = 20,
          repeats: int = 2, clock: Callable[[], float] = time.perf_counter,
          say: Callable[[str], None] = lambda _: None, tpu: str | None = None) -> "BenchReport | TpuReport":
    """The cost of training ``config`` here, and of the same config with each of ``against``.

    With ``tpu`` (a generation such as ``"v5e"`` or a slice such as ``"v5e:2x4"``) nothing is
    timed: the same parts are compiled here for that TPU and the report holds XLA's estimates
    (``zospi_jax.run.tpu.bench_tpu``; ``iterations`` and ``repeats`` do not apply).

    Args:
        config: the training config (as ``train`` takes it).
        env: a brax ``Env`` object, as ``train(config, env=...)`` takes it.
        population: members vmapped in one call (``train_population``'s seeds).
        against: other registered algorithms, timed on the same config in the same process.
        iterations: vectorised iterations per timed call.
        repeats: timed calls per part (the best counts), after a warm-up call.
        clock: seconds now (``time.perf_counter``).
        say: called with a line before each compile and timing (progress).
        tpu: compile for this TPU instead of timing this machine.

    Returns:
        A ``BenchReport``: one ``AlgoCost`` per algorithm, ``table()``, ``ratios()``, ``to_dict()``;
        with ``tpu``, a ``TpuReport`` of the same shape whose figures are estimates.

    Raises:
        zospi_jax.run.tpu.TpuError: ``tpu`` given without libtpu, or an unknown topology.
    """
    if tpu is not None:
        from zospi_jax.run.tpu import bench_tpu

        return bench_tpu(config, tpu, env=env, population=population, against=against, clock=clock, say=say)
    variants = [config] + [_variant(config, algo) for algo in against]  # every config checked before timing
    report = BenchReport(config, population, iterations)
    for variant in variants:
        report.rows.append(measure_algo(variant, env=env, population=population, iterations=iterations,
                                        repeats=repeats, clock=clock, say=say))
    return report
