"""Populations: many seeds and hyper-parameter settings trained in ONE compiled program.

A population is the cross product of seeds and values of traced fields (``HyperParams``:
learning rates, gamma, tau, noise scales, and the algorithm's traced settings such as ZOSPI's
``local_std``; ``traced_names``). The training chunk is a pure
function of the state and ``HyperParams``, so a population is its ``jax.vmap`` over stacked
states and stacked ``HyperParams`` leaves (rejax's recipe), run chunk by chunk by the run
driver (``driver.run``). Fields that fix shapes or control flow (``STATIC_FIELDS``: sizes,
widths, counts, algo, env, the algorithm's static settings...) cannot vary inside one program;
``train_population`` groups members by them and compiles once per group.

Sharding (``driver.prepare``): the member axis is placed on a one-axis ``Mesh`` of the local
devices with ``NamedSharding``; members are independent, so XLA partitions the vmapped
program without any communication. A group that does not divide evenly over the devices is
padded with copies of its first member, and the copies are dropped from the results.

Multi-host: after ``jax.distributed.initialize``, every process trains the members it owns
(a contiguous block of the member list, ``owned_by_this_process``) on its own local devices
and writes their results; members never talk to each other, so no cross-host traffic is
needed.

Memory: ``estimate_memory`` sizes the training state of one member with ``jax.eval_shape``
(no compilation, no allocation; the replay buffer dominates) and ``train_group`` refuses a
population whose estimate exceeds the device's capacity before compiling anything.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from zospi_jax.run import driver
from zospi_jax.config import Config, ConfigError, HyperParams
from zospi_jax.run.members import STATIC_FIELDS, TRACED_FIELDS, check_static, stack_inputs, static_key, traced_names
from zospi_jax.trainer import TrainState, make_trainer


class PopulationMemoryError(MemoryError):
    """A population's estimated memory exceeds the device's capacity; the message says both."""


# --- members and groups -----------------------------------------------------------------------

def expand_members(config: Config, seeds: Iterable[int] | None = None,
                   sweep: Mapping[str, Sequence[Any]] | None = None) -> list[Config]:
    """The cross product of ``sweep`` values and ``seeds`` as resolved configs.

    Args:
        config: the base config.
        seeds: seeds of every setting (default: ``[config.seed]``).
        sweep: field name -> values; any ``Config`` field (static fields make several
            groups, see ``group_members``).

    Returns:
        One validated ``Config`` per member, settings-major and seeds-minor.
    """
    seeds = [config.seed] if seeds is None else [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("a population needs at least one seed")
    sweep = dict(sweep or {})
    if "seed" in sweep:
        raise ConfigError("seeds are given with seeds=..., not in the sweep")
    for name, values in sweep.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
            raise ConfigError(f"sweep values of {name!r} must be a non-empty list, got {values!r}")
    names = list(sweep)
    return [config.merged({"seed": seed, **dict(zip(names, values))})
            for values in itertools.product(*sweep.values()) for seed in seeds]


def group_members(configs: Sequence[Config]) -> list[list[int]]:
    """Indices of ``configs`` grouped by ``static_key``, groups in order of first appearance."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(static_key(c), []).append(i)
    return list(groups.values())


def owned_by_this_process(num_members: int) -> list[int]:
    """Member indices this process trains: the ``process_index``-th of ``process_count``
    contiguous blocks. Members are listed settings-major, so a block keeps the seeds of a
    setting (and usually whole groups) together in one call."""
    k, p = jax.process_index(), jax.process_count()
    return list(range(k * num_members // p, (k + 1) * num_members // p))


# --- memory -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a population needs against what the device(s) hold."""

    state_bytes: int
    """One member's training state (parameters, targets, optimiser states, replay, envs)."""
    replay_bytes: int
    """The part of ``state_bytes`` that is the replay buffer."""
    member_bytes: int
    """Estimated peak of one member: the state twice (a conservative allowance for copies XLA
    may make of the scan carry) plus the activations of one update."""
    members_per_device: int
    needed_bytes: int
    """Peak on the most loaded device (or on the host, when the devices share its RAM)."""
    capacity_bytes: int
    capacity_source: str

    @property
    def fits(self) -> bool:
        return self.needed_bytes <= self.capacity_bytes

    def describe(self) -> str:
        return (f"about {_gib(self.needed_bytes)} for {self.members_per_device} member(s) per device "
                f"({_gib(self.member_bytes)} each, of which replay {_gib(self.replay_bytes)}); "
                f"{self.capacity_source} has {_gib(self.capacity_bytes)}")


def _gib(n: int) -> str:
    return f"{n / 2**30:.3g} GiB"


def _tree_bytes(tree) -> int:
    return int(sum(math.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)))


def device_capacity(device: jax.Device) -> tuple[int, str, bool]:
    """(bytes, description, shared_with_host): the accelerator's memory limit from
    ``memory_stats()``, else the host's physical RAM (CPU devices share it)."""
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"]), f"device {device.device_kind} ({device.platform})", False
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return int(ram), f"the host ({device.platform} devices share its RAM)", True


def estimate_memory(config: Config, population: int, devices: Sequence[jax.Device] | None = None,
                    env: Any = None) -> MemoryEstimate:
    """Estimates the peak bytes of training ``population`` members of ``config`` at once.

    Shapes come from ``jax.eval_shape`` of the trainer's ``init``: nothing is compiled or
    allocated. Activations are a rough allowance: the candidate scoring of one ZOSPI update
    (batch x candidates x widest layer, for every critic) dominates them.
    """
    devices = list(devices or jax.local_devices())
    trainer = make_trainer(config, env)
    hp = config.hyperparams()
    state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), hp)
    state_bytes = _tree_bytes(state)
    replay_bytes = _tree_bytes(state.replay)
    # Candidate scoring is forward-only (its targets are stop-gradient): about two layers of
    # batch x candidates rows live at once; the critic's backward pass keeps every layer of
    # one batch, three buffers each.
    rows = config.batch_size * trainer.algorithm.scored_actions(config)
    width = max(config.critic_hidden + config.actor_hidden)
    backward = 3 * config.batch_size * (len(config.critic_hidden) + 1)
    activations = 4 * width * trainer.schedule.num_critics * (2 * rows + backward)
    member_bytes = 2 * state_bytes + activations
    used = min(population, len(devices))
    per_device = math.ceil(population / used)
    capacity, source, shared = device_capacity(devices[0])
    needed = member_bytes * (per_device * used if shared else per_device)
    return MemoryEstimate(state_bytes, replay_bytes, member_bytes, per_device, needed, capacity, source)


# --- training ---------------------------------------------------------------------------------
@dataclass
class GroupResult:
    """One compiled call's members."""

    indices: list[int]
    """Positions of these members in the full member list."""
    configs: list[Config]
    state: TrainState
    """Final training states stacked on a leading member axis (padding dropped)."""
    metrics: dict[str, np.ndarray]
    """One ``[members, evaluations]`` array per ``ChunkMetrics`` field."""


def train_group(configs: Sequence[Config], *, indices: Sequence[int] | None = None,
                devices: Sequence[jax.Device] | None = None, check_memory: bool = True,
                progress: bool = False, env: Any = None) -> GroupResult:
    """Trains members that share every static field as one vmapped population (``driver.run``).

    Args:
        configs: the members (same ``static_key``; seeds and traced fields may differ).
        indices: their positions in a larger member list (default ``0..P-1``).
        devices: the devices to shard the population over (default: all local devices).
        check_memory: refuse before compiling when ``estimate_memory`` says it cannot fit.
        progress: a progress bar over the group's run.
        env: a brax ``Env`` object to train on instead of the registered ``config.env``.

    Returns:
        A ``GroupResult``; member i equals ``runner.train(configs[i])`` up to float rounding.

    Raises:
        ConfigError: the members differ in a static field.
        PopulationMemoryError: the population does not fit (the message gives both numbers).
    """
    configs = list(configs)
    check_static(configs)
    indices = list(range(len(configs)) if indices is None else indices)
    population = len(configs)
    if check_memory:
        estimate = estimate_memory(configs[0], population, devices, env)
        if not estimate.fits:
            raise PopulationMemoryError(
                f"a population of {population} member(s) of this config does not fit: {estimate.describe()}. "
                "Train fewer members per call, lower buffer_size, or use more devices.")
    result = driver.run(configs, devices=devices, progress=progress, env=env)
    state = result.state if population > 1 else jax.tree.map(lambda x: x[None], result.state)
    metrics = {k: v for k, v in result.metrics.items() if k != "wall_time"}
    return GroupResult(indices=indices, configs=configs, state=state, metrics=metrics)


def train_population(config: Config, seeds: Iterable[int] | None = None,
                     sweep: Mapping[str, Sequence[Any]] | None = None, *,
                     devices: Sequence[jax.Device] | None = None, check_memory: bool = True,
                     env: Any = None) -> list[GroupResult]:
    """Trains the cross product of ``sweep`` values and ``seeds``: one compiled call per group
    of members sharing their static fields.

    Args:
        config: the base config.
        seeds: seeds of every setting (default ``[config.seed]``); member seed s starts from
            ``PRNGKey(s)``, as ``runner.train`` does.
        sweep: field or algorithm setting -> list of values. Traced ones (``traced_names``) vary inside one call;
            static fields (``STATIC_FIELDS``) split the population into groups.
        devices: local devices to shard each group over (default: all).
        check_memory: refuse a group that ``estimate_memory`` says cannot fit.
        env: a brax ``Env`` object every member trains on instead of the registered ``config.env``.

    Returns:
        One ``GroupResult`` per group, with the members this process owns (all of them on
        one host; see ``owned_by_this_process`` after ``jax.distributed.initialize``).
    """
    members = expand_members(config, seeds, sweep)
    owned = owned_by_this_process(len(members))
    results = []
    for group in group_members([members[i] for i in owned]):
        idx = [owned[j] for j in group]
        results.append(train_group([members[i] for i in idx], indices=idx, devices=devices,
                                   check_memory=check_memory, env=env))
    return results


def member_metrics(results: Sequence[GroupResult]) -> dict[int, dict[str, np.ndarray]]:
    """Member index -> its metrics (one array per ``ChunkMetrics`` field)."""
    return {i: {k: v[j] for k, v in r.metrics.items()} for r in results for j, i in enumerate(r.indices)}

