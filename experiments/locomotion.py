"""The paper's MuJoCo table on Brax/MJX: ZOSPI and TD3 (this project), 300k steps, several seeds.

Each (task, algorithm) trains all seeds as one vmapped population (seed i uses ``PRNGKey(i)``)
through the run driver (``zospi_jax.run.driver.run``, in ``run``). Settings are the authors' adapted
to batched training and are identical for ZOSPI and TD3 except the policy-improvement rule (see
``SETTINGS``):

    python -m experiments.locomotion --out results/locomotion                 # 5 tasks x 2 algos, 300k, 5 seeds, 40 envs
    python -m experiments.locomotion --out results/locomotion --tasks hopper --steps 100000 --seeds 3
    python -m experiments.locomotion --out results/locomotion --tasks hopper --num-envs 8      # 8 envs, 8 updates/step
    python -m experiments.locomotion --out /tmp/loco --tasks hopper --steps 64 --seeds 2 --smoke   # CI-sized

Writes ``runs/<task>-<algo>.json`` after every chunk (``eval_every`` steps; a call cut short keeps
the curve so far, marked ``complete: false`` and shown as partial in the table), then ``returns.csv`` (task, algo, seed, env_steps, eval_return), ``table.md``
(per task and method: final return mean +- std, last-3 mean, IQM with its interval, the paper's
number; P(ZOSPI > TD3): ``tables``) and ``curves-<task>.png``. ``--algos td3-rejax sac-brax`` adds
rejax's TD3 and brax's SAC on the same envs, budget and seeds (``experiments/peers.py``).
Each run's driver folder ``runs/<task>-<algo>/`` holds its ``config.json`` and ``metrics.csv``;
a finished run also saves its final policies there (every seed's actor parameters and observation
statistics, one ``zospi_jax.storage.policy`` folder under ``policies/``; ``zospi eval RUN --member SEED``). ``--reward-terms`` adds ``final_terms`` to a
finished run's file: one more evaluation of the final policies taken apart into episode length,
brax's reward terms and forward distance (is a return survival or progress?);
``--terms-from-policies`` computes them afterwards, on any machine, from the saved policies. Each run file records the versions and device it trained on; ``versions.json`` records the last
training call's. ``--report-only`` rebuilds the report from ``runs/`` and leaves ``versions.json`` alone.

Runs longer than one call: ``--checkpoint`` saves every seed's whole training state (replay buffer
included) after each chunk in ``runs/<task>-<algo>/checkpoints/`` (zospi_jax.storage.checkpointing, one
kept, removed when the run finishes); ``--resume`` continues each unfinished run from there, exactly (the
same chunks, keys and returns as an unbroken run), and skips finished ones; ``--max-chunks N``
stops each run after N chunks of this call::

    python -m experiments.locomotion --out results/loco --tasks hopper --algos zospi --checkpoint --max-chunks 5
    python -m experiments.locomotion --out results/loco --tasks hopper --algos zospi --resume
"""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from experiments import peers
from experiments.common import ScriptError, exit_on_script_error, progress_bar, write_json, write_versions
from experiments.peers import PEERS
from zospi_jax import Config, ConfigError
from zospi_jax.analysis import stats
from zospi_jax.run import driver
from zospi_jax.storage import checkpointing, policy
from zospi_jax.config import coerce_values, merge_layers, preset_values, settings_mapping
from zospi_jax.algos import algorithm_names, all_setting_names
from zospi_jax.storage.provenance import versions
from zospi_jax.trainer import greedy_episode_terms, make_trainer

TASKS = ("hopper", "walker2d", "halfcheetah", "ant", "humanoid")
# The paper's returns at 300k interactions (gym MuJoCo -v2), read from its learning-curve figure.
PAPER = {"hopper": (2784, 2317), "walker2d": (3776, 1679), "halfcheetah": (8334, 7014),
         "ant": (2131, 892), "humanoid": (3288, 663)}
# The authors' settings, adapted to batched envs: 40 envs with 40 updates per vectorised
# step keep one update per interaction (TD3's ratio; the width of docs/results/locomotion.md's
# table); batch 256 for both (the authors' ZOSPI used batch 25 with 10 updates per
# step); 10k random steps instead of 25k for 300k-step runs; ZOSPI: 50 local (uniform, +-0.25, the
# authors' code) + 50 global candidates, eps_uniform 0.1 as in their code. TD3 keeps its
# defaults (no uniform exploration).
# The values live in the "locomotion" preset (zospi_jax/presets/locomotion.yaml); the run sets
# env, algo, total_steps and eval_every itself. The preset's ZOSPI settings (n_local, ...) reach
# only the algorithms that declare them (Config drops the others' settings).
_PRESET = preset_values("locomotion")
_RUN_OWN = ("env", "algo", "total_steps", "eval_every")
SETTINGS = {k: v for k, v in _PRESET.items() if k not in _RUN_OWN}
"""What every algorithm of the table gets (the algorithm's own settings among them are kept by
the algorithms that declare them)."""
UNIFORM_EXPLORATION = ("zospi",)
"""The algorithms that keep the preset's eps_uniform (the authors' uniform exploration); the
others explore with their own noise alone (eps_uniform 0, TD3's default)."""
SMOKE = dict(num_envs=2, updates_per_step=1, batch_size=16, actor_hidden=(8,), critic_hidden=(8,), start_steps=16,
             buffer_size=256, eval_episodes=1, n_local=2, n_global=2, episode_length=8)


@dataclass(frozen=True)
class Args:
    """The locomotion table's settings (every field a flag: --out, --tasks, --num-envs ...)."""

    out: Path
    """Results folder: runs/, returns.csv, table.md, curves-<task>.png, versions.json."""
    tasks: tuple[Literal[TASKS], ...] = TASKS
    """Brax tasks to train."""
    algos: tuple[Literal[algorithm_names() + PEERS], ...] = ("zospi", "td3")
    """Methods to train: zospi, td3 (this project's); td3-rejax, sac-brax (peers on the same envs,
    experiments/peers.py)."""
    steps: int = 300_000
    """Environment interactions per seed."""
    eval_every: int = 0
    """Interactions between evaluations (0: steps / 10)."""
    seeds: int = 5
    """Seeds per (task, method), trained as one vmapped population (seed i: PRNGKey(i))."""
    num_envs: int = 0
    """Envs per agent, with as many updates per vectorised step (0: SETTINGS' 40). MJX physics is
    latency-bound on a GPU, so wider runs take fewer sequential steps; it must divide the
    evaluation interval (e.g. 8, 40, 48 at 300k steps)."""
    updates_per_step: int = 0
    """Gradient updates per vectorised step (0: as many as --num-envs, one update per interaction);
    e.g. --num-envs 8 --updates-per-step 80 makes 10 updates per interaction. zospi and td3 only."""
    preset: str | None = None
    """A named preset (zospi presets) over SETTINGS, before --smoke, --num-envs and
    --updates-per-step, for every algorithm alike (e.g. --preset authors: batch 25, 10 updates
    per interaction, 25k random steps; its ZOSPI settings reach ZOSPI alone, and its eps_uniform
    the UNIFORM_EXPLORATION algorithms). zospi and td3 only."""
    algo_kwargs: tuple[str, ...] = ()
    """Algorithm settings as NAME=VALUE, after --preset, for every algorithm of --algos that
    declares them (the others run without them; ``zospi algos`` lists them), e.g. ``--algos td3
    --algo-kwargs actor_every=1``: TD3 with its actor on every update, like ZOSPI's."""
    smoke: bool = False
    """Tiny networks and 8-step episodes (tests)."""
    reward_terms: bool = False
    """After a finished run, one more evaluation of the final policies taken apart: episode
    length, each brax reward term and forward distance, saved as final_terms in the run file."""
    terms_from_policies: bool = False
    """Compute final_terms for every finished run in OUT/runs that has saved policies and no
    terms yet, on this machine, then rebuild the report."""
    checkpoint: bool = False
    """After every chunk, save all seeds' whole training state (replay buffer included: about
    0.1 GB per seed for hopper at the 1M buffer) in runs/<task>-<algo>/checkpoints, so that
    --resume can continue the run if this call stops; removed when the run finishes."""
    resume: bool = False
    """Continue each unfinished run from its checkpoint (the same settings are required), start
    the others, skip finished ones; keeps checkpointing."""
    max_chunks: int = 0
    """Stop each run after this many chunks of this call (0: no limit)."""
    report_only: bool = False
    """Rebuild the report from runs/ without training."""


def config_for(task: str, algo: str, args) -> Config:
    settings = dict(SETTINGS)
    preset = getattr(args, "preset", None)
    if preset:
        settings = merge_layers(settings, {k: v for k, v in preset_values(preset).items() if k not in _RUN_OWN})
    if algo not in UNIFORM_EXPLORATION:
        settings["eps_uniform"] = 0.0
    if args.smoke:
        settings = merge_layers(settings, coerce_values(SMOKE))
    if args.num_envs:  # one update per interaction at any width: num_envs updates per vectorised step
        settings.update(num_envs=args.num_envs, updates_per_step=args.num_envs)
    if getattr(args, "updates_per_step", 0):
        settings.update(updates_per_step=args.updates_per_step)
    config = Config.from_dict(dict(env=task, algo=algo, total_steps=args.steps,  # the preset serves every algo
                                   eval_every=args.eval_every or args.steps // 10 or 1, **settings), drop_foreign=True)
    extra = settings_mapping(getattr(args, "algo_kwargs", ()))
    unknown = sorted(set(extra) - all_setting_names())
    if unknown:
        raise ConfigError(f"--algo-kwargs: no algorithm has a setting {unknown[0]!r} (zospi algos lists them)")
    own = {k: v for k, v in extra.items() if k in config.algorithm.setting_names}
    return config.with_settings(**own) if own else config


def run(task: str, algo: str, args: Args, run_file: Path | None = None, bar=None) -> dict:
    """All seeds of one (task, algo) as one population through ``driver.run``; the run file
    (``run_file``) is rewritten after every chunk, so a call that stops keeps the curve so far,
    marked ``complete: false``. With ``args.checkpoint`` (or ``args.resume``) the driver keeps
    the population's whole state in ``runs/<task>-<algo>/checkpoints`` after every chunk, and
    ``args.resume`` continues from it; the checkpoints are removed once the run is complete.

    ``result["run_s"]`` sums the time spent in finished training chunks over all calls:
    compiles, restores, saves and a chunk cut off by a call's time limit are not in it. ``bar``
    (``common.progress_bar``) advances with every chunk."""
    config = config_for(task, algo, args)
    members = [config.replace(seed=s) for s in range(args.seeds)]
    run_dir = args.out / "runs" / f"{task}-{algo}"
    resume = args.resume and (run_dir / "config.json").is_file()
    if not resume and run_dir.exists():  # a fresh start: no stale state to mix in
        shutil.rmtree(run_dir)
    previous = json.loads(run_file.read_text()) if resume and run_file is not None and run_file.is_file() else {}
    result = dict(task=task, algo=algo, config=config.to_dict(), versions=previous.get("versions", versions()),
                  run_s=0.0, steps=[], returns=[[] for _ in members], complete=False, num_chunks=config.num_chunks)
    at = checkpointing.latest_step(run_dir) if resume else None
    if at is not None:
        result["resumes"] = [*previous.get("resumes", []), dict(at_env_steps=at, versions=versions())]
        print(f"{task:>12} {algo:>6}: resumed at {at} steps", flush=True)

    def on_chunk(report: driver.ChunkReport) -> None:
        if bar is not None:
            bar.update(report.env_steps - (result["steps"][-1] if result["steps"] else 0))
            bar.set_postfix(run=f"{task} {algo}", eval_return=f"{np.mean(report.metrics['eval_return']):.0f}",
                            refresh=False)
        result["run_s"] = report.train_s
        result["steps"] = [int(s) for s in report.history["env_steps"][0]]
        result["returns"] = report.history["eval_return"].tolist()
        result["complete"] = report.complete
        if run_file is not None:
            write_json(run_file, result)
        print(f"{task:>12} {algo:>6}: {result['steps'][-1]:>8} steps  return {np.mean(report.metrics['eval_return']):8.1f}  "
              f"{result['run_s']:6.0f} s", flush=True)

    out = driver.run(members, run_dir=run_dir, resume=resume, start_over=True, progress=False, on_chunk=on_chunk,
                     max_chunks=args.max_chunks, checkpoint=args.checkpoint or args.resume,
                     checkpoint_every=config.eval_every, keep_checkpoints=1, remove_checkpoints_when_done=True,
                     desc=f"{task} {algo}")
    result["compile_s"] = out.compile_s
    if out.complete and args.reward_terms:
        result["final_terms"] = final_terms(out.program.trainer, out.state.actor_params, out.state.obs_stats,
                                            args.seeds)
        _print_terms(task, algo, result["final_terms"])
    if run_file is not None:
        write_json(run_file, result)
    return result


def _print_terms(task: str, algo: str, terms: dict[str, list[float]]) -> None:
    for name, per_seed in terms.items():
        print(f"{task:>12} {algo:>6}: final {name:>16} per seed " + " ".join(f"{v:9.1f}" for v in per_seed),
              flush=True)


def policy_dir(run_file: Path) -> Path | None:
    """Where a run file's final policies are: its driver folder ``runs/<task>-<algo>/`` (its
    newest ``policies/<env_steps>/``), or ``runs/<task>-<algo>-policy/`` (older runs); None if
    neither exists. Both are read by ``zospi_jax.storage.policy.read_policy``."""
    run_dir = run_file.with_suffix("")
    if (run_dir / policy.POLICIES).is_dir():
        return run_dir
    older = run_file.with_name(run_file.stem + "-policy")
    return older if older.is_dir() else None


def terms_from_policies(run_file: Path, policies: Path) -> dict[str, list[float]]:
    """``final_terms`` of a finished run, from its saved policies (stacked over seeds) and the
    trainer rebuilt from the run file's config."""
    result = json.loads(run_file.read_text())
    trainer = make_trainer(Config.from_dict(result["config"]))
    saved = policy.read_policy(policies)
    return final_terms(trainer, saved.actor_params, saved.obs_stats, saved.members)


def final_terms(trainer, actor_params, obs_stats, seeds: int) -> dict[str, list[float]]:
    """One more greedy evaluation of every seed's final policy (``eval_episodes`` episodes from
    fresh resets), taken apart by ``greedy_episode_terms``: per seed, the mean over episodes of
    the return, the episode length, each reward term and the forward distance."""
    env, info, config = trainer.env_info.env, trainer.env_info, trainer.config

    def terms(actor, stats, key):
        starts = jax.vmap(env.reset)(jax.random.split(key, config.eval_episodes))
        act = lambda obs: trainer.policy(actor, stats, obs)  # noqa: E731
        return {k: jnp.mean(v) for k, v in greedy_episode_terms(env, act, starts, info.episode_length).items()}

    keys = jax.random.split(jax.random.PRNGKey(10**6), seeds)  # not any training seed's key
    # Host arrays, whether they come from the training state or from the saved policies: one
    # program for both (a second call on this machine finds it in the compilation cache).
    actor_params, obs_stats = jax.tree.map(np.asarray, (actor_params, obs_stats))
    out = jax.jit(jax.vmap(terms))(actor_params, obs_stats, keys)  # every leaf stacked over seeds
    return {k: np.asarray(v).tolist() for k, v in out.items()}


def add_terms_from_policies(out: Path) -> None:
    """``final_terms`` (with this machine's versions as ``final_terms_versions``) for each
    finished run file that has a policy folder and no terms."""
    for run_file in sorted((out / "runs").glob("*.json")):
        result = json.loads(run_file.read_text())
        policies = policy_dir(run_file)
        if not result.get("complete") or "final_terms" in result or policies is None:
            continue
        result["final_terms"] = terms_from_policies(run_file, policies)
        result["final_terms_versions"] = versions()
        run_file.write_text(json.dumps(result))
        _print_terms(result["task"], result["algo"], result["final_terms"])


METHODS = {"zospi": "ZOSPI (ours)", "td3": "TD3 (ours)", "sac": "SAC (ours)", "td3-rejax": "TD3 (rejax)",
           "sac-brax": "SAC (brax)"}


def _cell(run: dict) -> str:
    """Final evaluation return, mean +- std over seeds; a run cut short says where it stopped."""
    finals = [curve[-1] for curve in run["returns"]]
    text = f"{np.mean(finals):.0f} +- {np.std(finals):.0f}"
    if run.get("complete", True):
        return text
    planned = run.get("settings", {}).get("seeds", len(finals))
    if len(finals) < planned:  # brax's SAC runs its seeds one after another
        return f"{text} (partial: {len(finals)} of {planned} seeds)"
    return f"{text} (partial: {run['steps'][-1]} steps)"


def platform(run: dict) -> str:
    """Where a run ran and at which float32 matmul precision: "cpu, float32" (a CPU's default), or
    the card and ``matmul_precision`` ("NVIDIA H200, default": TF32 on that card). "unknown" for
    runs that did not record their device."""
    device = (run.get("versions") or {}).get("device") or run.get("device")
    if not device:
        return "unknown"
    if device == "cpu":
        return "cpu, float32"
    return f"{device}, {(run.get('config') or {}).get('matmul_precision', 'default')}"


def _row(task: str, algo: str, run: dict | None) -> str:
    paper = {"zospi": PAPER[task][0], "td3": PAPER[task][1]}.get(algo, "")
    label = METHODS.get(algo, algo)
    if run is None or not run["returns"]:
        why = f"not run ({run['not_run']})" if run and "not_run" in run else "not run"
        return f"| {task} | {label} | | | {why} | | | {paper} | |"
    last = stats.last_mean(run["returns"])
    if run.get("complete", True):
        value, (low, high) = stats.iqm_interval([[c[-1] for c in run["returns"]]])
        iqm = f"{value:.0f} [{low:.0f}, {high:.0f}]"
    else:
        iqm = "(partial)"
    return (f"| {task} | {label} | {run['steps'][-1]} | {len(run['returns'])} | {_cell(run)} | "
            f"{np.mean(last):.0f} +- {np.std(last):.0f} | {iqm} | {paper} | {platform(run)} |")


def _finals(run: dict | None) -> list[float] | None:
    """A finished run's final returns per seed (None for a run absent, not run or cut short)."""
    if run is None or not run["returns"] or not run.get("complete", True):
        return None
    return [c[-1] for c in run["returns"]]


def _tasks_label(n: int) -> str:
    return f"{n} finished task" + ("s" if n > 1 else "")


def tables(runs: list[dict]) -> str:
    """The report's tables. One row per (task, method) for every task with a run: the final
    return (mean +- std over seeds), the per-seed mean of the last three evaluations (mean +-
    std), and the interquartile mean of the final return with its 95% stratified-bootstrap
    interval (zospi_jax.analysis.stats); then, per method, the IQM over all the tasks it finished, each
    final return divided by the paper's TD3 at 300k (the tasks' returns differ in scale). The
    second table: the probability that a ZOSPI seed beats a TD3 seed, and that this project's TD3
    beats rejax's, per task and averaged over the tasks where both finished, with intervals."""
    by_task = {task: {r["algo"]: r for r in runs if r["task"] == task} for task in TASKS}
    algos = list(METHODS) + sorted({r["algo"] for r in runs} - set(METHODS))
    lines = ["| task | method | steps | seeds | final return | last 3 evaluations | IQM of final [95% CI] | paper | "
             "device, matmul precision |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for task, mine in by_task.items():
        if mine:
            lines += [_row(task, algo, mine.get(algo)) for algo in algos]
    for algo in algos:
        normalised = [np.asarray(f) / PAPER[t][1] for t, mine in by_task.items()
                      if (f := _finals(mine.get(algo))) is not None]
        if normalised:
            value, (low, high) = stats.iqm_interval(normalised)
            lines.append(f"| {_tasks_label(len(normalised))} | {METHODS.get(algo, algo)} | | | | | "
                         f"{value:.2f} [{low:.2f}, {high:.2f}] of paper's TD3 | | |")
    notes = [f"{METHODS[a]}: {peers.NOTES[a]}." for a in PEERS if any(r["algo"] == a for r in runs)]
    pairs = (("zospi", "td3"), ("td3", "td3-rejax"))
    lines += [""] + [f"Note: {n}" for n in notes] + ([""] if notes else [])
    lines += ["| task | P(ZOSPI (ours) > TD3 (ours)) [95% CI] | P(TD3 (ours) > TD3 (rejax)) [95% CI] |",
              "| --- | --- | --- |"]
    overall = {pair: ([], []) for pair in pairs}
    for task, mine in by_task.items():
        if not mine:
            continue
        cells = []
        for x, y in pairs:
            fx, fy = _finals(mine.get(x)), _finals(mine.get(y))
            if fx is None or fy is None:
                cells.append("not run")
                continue
            where_x, where_y = platform(mine[x]), platform(mine[y])
            if where_x != where_y or "unknown" in (where_x, where_y):  # another precision is another program
                cells.append(f"no same-device pair ({where_x} vs {where_y})")
                continue
            overall[(x, y)][0].append(fx)
            overall[(x, y)][1].append(fy)
            value, (low, high) = stats.improvement_interval([fx], [fy])
            cells.append(f"{value:.2f} [{low:.2f}, {high:.2f}] ({len(fx)} vs {len(fy)} seeds)")
        lines.append(f"| {task} | {cells[0]} | {cells[1]} |")
    cells = []
    for pair in pairs:
        fx, fy = overall[pair]
        if len(fx) > 1:
            value, (low, high) = stats.improvement_interval(fx, fy)
            cells.append(f"{value:.2f} [{low:.2f}, {high:.2f}] ({len(fx)} tasks)")
        else:
            cells.append("")
    if any(cells):
        lines.append(f"| all same-device tasks | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def report(out: Path) -> str:
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    with (out / "returns.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "algo", "seed", "env_steps", "eval_return"])
        for r in runs:
            for seed, curve in enumerate(r["returns"]):
                for step, value in zip(r["steps"], curve):
                    writer.writerow([r["task"], r["algo"], seed, step, f"{value:.3f}"])
    table = tables(runs)
    (out / "table.md").write_text(table)
    try:
        from zospi_jax.analysis.plotting import plot_curves
    except ImportError:
        return table
    for task in {r["task"] for r in runs if r["returns"]}:
        mine = [r for r in runs if r["task"] == task and r["returns"]]
        plot_curves({r["algo"]: r["returns"] for r in mine}, {r["algo"]: r["steps"] for r in mine},
                    out / f"curves-{task}.png", title=f"{task} (Brax/MJX)")
    return table


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=argv, description=__doc__)
    with exit_on_script_error("locomotion"):
        return _main(args)


def _main(args: Args) -> int:
    if args.max_chunks < 0:
        raise ScriptError(f"--max-chunks must be >= 0, got {args.max_chunks}")
    if args.terms_from_policies:
        add_terms_from_policies(args.out)
        args = dataclasses.replace(args, report_only=True)
    if not args.report_only:  # the curve's x-axis is the chunk grid: it must land exactly on --steps
        for task, algo in ((t, a) for t in args.tasks for a in args.algos):
            if algo in PEERS:
                if args.preset or args.updates_per_step:
                    raise ScriptError(f"{task}/{algo}: --preset and --updates-per-step apply to zospi and td3 only")
                try:
                    peers.check(peers.settings_for(task, algo, args), algo)
                except peers.PeerError as err:
                    raise ScriptError(f"{task}/{err}") from None
                continue
            try:
                c = config_for(task, algo, args)
            except ConfigError as err:
                raise ScriptError(f"{task}/{algo}: {err}") from None
            if c.eval_every % c.num_envs or c.total_steps % c.eval_every:
                raise ScriptError(f"{task}/{algo}: the evaluation interval ({c.eval_every} steps) must be a multiple "
                                  f"of num_envs ({c.num_envs}) and divide --steps ({c.total_steps})")
    (args.out / "runs").mkdir(parents=True, exist_ok=True)
    if not args.report_only:  # a rebuilt report keeps the record of the machine that trained (each run file has its own)
        write_versions(args.out, args)
        ours = [a for a in args.algos if a not in PEERS]
        bar = progress_bar(len(args.tasks) * len(ours) * args.steps, "locomotion", enabled=bool(ours))
        for task in args.tasks:
            for algo in args.algos:
                path = args.out / "runs" / f"{task}-{algo}.json"
                if args.resume and path.is_file() and json.loads(path.read_text()).get("complete"):
                    print(f"{task:>12} {algo:>6}: finished before, skipped (--resume)", flush=True)
                    bar.update(args.steps if algo not in PEERS else 0)
                    continue
                try:
                    if algo in PEERS:
                        result = peers.run(task, algo, args, save=lambda r, path=path: path.write_text(json.dumps(r)),
                                           state_dir=args.out / "runs" / f"{task}-{algo}-state", run_file=path)
                        continue
                    result = run(task, algo, args, path, bar)
                except checkpointing.CheckpointError as err:
                    raise ScriptError(f"{task}/{algo}: {err}") from None
                finally:
                    bar.refresh()
                print(f"{task:>12} {algo:>6}: final {np.mean([c[-1] for c in result['returns']]):8.1f}  "
                      f"compile {result['compile_s']:.0f} s  run {result['run_s']:.0f} s", flush=True)
        bar.close()
    print(report(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
