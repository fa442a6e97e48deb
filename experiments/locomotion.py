"""The paper's MuJoCo table on Brax/MJX: ZOSPI and TD3 (this project), 300k steps, several seeds.

Each (task, algorithm) trains all seeds as one vmapped population (seed i uses ``PRNGKey(i)``),
one jitted chunk at a time (``run``). Settings are the authors' adapted to batched training and are
identical for ZOSPI and TD3 except the policy-improvement rule (see ``SETTINGS``):

    python experiments/locomotion.py --out results/locomotion                 # 5 tasks x 2 algos, 300k, 5 seeds, 40 envs
    python experiments/locomotion.py --out results/locomotion --tasks hopper --steps 100000 --seeds 3
    python experiments/locomotion.py --out results/locomotion --tasks hopper --num-envs 8      # 8 envs, 8 updates/step
    python experiments/locomotion.py --out /tmp/loco --tasks hopper --steps 64 --seeds 2 --smoke   # CI-sized

Writes ``runs/<task>-<algo>.json`` after every chunk (``eval_every`` steps; a call cut short keeps
the curve so far, marked ``complete: false`` and shown as partial in the table), then ``returns.csv`` (task, algo, seed, env_steps, eval_return), ``table.md``
(final return mean +- std beside the paper's numbers) and ``curves-<task>.png``.
A finished run also saves its final policies (every seed's actor parameters and observation
statistics, orbax) in ``runs/<task>-<algo>-policy/``. ``--reward-terms`` adds ``final_terms`` to a
finished run's file: one more evaluation of the final policies taken apart into episode length,
brax's reward terms and forward distance (is a return survival or progress?);
``--terms-from-policies`` computes them afterwards, on any machine, from the saved policies. Each run file records the versions and device it trained on; ``versions.json`` records the last
training call's. ``--report-only`` rebuilds the report from ``runs/`` and leaves ``versions.json`` alone.

Runs longer than one call: ``--checkpoint`` saves every seed's whole training state (replay buffer
included) after each chunk in ``runs/<task>-<algo>-state/`` (zospi_jax.checkpointing, one kept,
removed when the run finishes); ``--resume`` continues each unfinished run from there, exactly (the
same chunks, keys and returns as an unbroken run), and skips finished ones; ``--max-chunks N``
stops each run after N chunks of this call::

    python experiments/locomotion.py --out results/loco --tasks hopper --algos zospi --checkpoint --max-chunks 5
    python experiments/locomotion.py --out results/loco --tasks hopper --algos zospi --resume
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from zospi_jax import Config, checkpointing  # noqa: E402
from zospi_jax.presets import load_preset  # noqa: E402
from zospi_jax.runner import versions  # noqa: E402
from zospi_jax.training import greedy_episode_terms, make_trainer, trainer_population_axes  # noqa: E402

TASKS = ("hopper", "walker2d", "halfcheetah", "ant", "humanoid")
# ../shared/REFERENCE.md, read from the paper's figure at 300k interactions (gym MuJoCo -v2).
PAPER = {"hopper": (2784, 2317), "walker2d": (3776, 1679), "halfcheetah": (8334, 7014),
         "ant": (2131, 892), "humanoid": (3288, 663)}
# The authors' settings (REFERENCE.md), adapted to batched envs: 40 envs with 40 updates per
# vectorised step keep one update per interaction (TD3's ratio; the width of docs/locomotion.md's
# complete table); batch 256 for both (the authors' ZOSPI used batch 25 with 10 updates per
# step); 10k random steps instead of 25k at this budget; ZOSPI: 50 local (uniform, +-0.25, the
# authors' code) + 50 global candidates, eps_uniform 0.1 as in their code. TD3 keeps its
# defaults (no uniform exploration).
# The values live in the "locomotion" preset (zospi_jax/presets/locomotion.yaml); the run sets
# env, algo, total_steps and eval_every itself, and TD3 gets the shared values only.
_PRESET = load_preset("locomotion").values
_ZOSPI_ONLY = ("n_local", "n_global", "local_dist", "local_std", "eps_uniform")
SETTINGS = {k: v for k, v in _PRESET.items() if k not in (*_ZOSPI_ONLY, "env", "algo", "total_steps", "eval_every")}
ALGO_SETTINGS = {"zospi": {k: _PRESET[k] for k in _ZOSPI_ONLY}, "td3": dict()}
SMOKE = dict(num_envs=2, updates_per_step=1, batch_size=16, actor_hidden=(8,), critic_hidden=(8,), start_steps=16,
             buffer_size=256, eval_episodes=1, n_local=2, n_global=2, episode_length=8)


def config_for(task: str, algo: str, args) -> Config:
    settings = {**SETTINGS, **ALGO_SETTINGS[algo]}
    if args.smoke:
        settings.update(SMOKE)
    if args.num_envs:  # one update per interaction at any width: num_envs updates per vectorised step
        settings.update(num_envs=args.num_envs, updates_per_step=args.num_envs)
    return Config(env=task, algo=algo, total_steps=args.steps, eval_every=args.eval_every or args.steps // 10 or 1,
                  **settings)


def run(task: str, algo: str, args, save=lambda result: None, save_policies=lambda state: None,
        state_dir: Path | None = None) -> dict:
    """All seeds of one (task, algo), vmapped, chunk by chunk (one chunk = ``eval_every`` steps
    and an evaluation). The same computation as ``jax.vmap(make_train(config))``, whose scan
    over chunks is unrolled here into a Python loop so that progress is printed and the result so
    far is saved (``save``) after every chunk: a call that hits its time limit keeps the curve up
    to the last finished chunk, marked ``complete: false``.

    With ``state_dir`` and ``args.checkpoint`` (or ``args.resume``) the whole population state
    and the result so far are also saved there after every chunk; with ``args.resume`` a run
    whose ``state_dir`` holds a checkpoint continues from it (its config must be this one) and
    records the call in ``result["resumes"]``. ``args.max_chunks`` (0: no limit) stops after that
    many chunks of this call. The state folder is removed once the run is complete.

    ``result["run_s"]`` sums the time spent in finished training chunks over all calls: compiles,
    restores, saves and a chunk cut off by a call's time limit are not in it."""
    config = config_for(task, algo, args)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(args.seeds))
    hp = config.hyperparams()
    trainer = make_trainer(config)
    start = time.perf_counter()
    axes = trainer_population_axes(trainer, hp)  # shared counters keep the conds
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None), out_axes=axes))(keys, hp)
    chunk = jax.jit(jax.vmap(trainer.train_chunk, in_axes=(axes, None), out_axes=(axes, 0)), donate_argnums=0)
    chunk = chunk.lower(state, hp).compile()
    compile_s = time.perf_counter() - start
    result = dict(task=task, algo=algo, config=config.to_dict(), versions=versions(), compile_s=compile_s, run_s=0.0,
                  steps=[], returns=[[] for _ in range(args.seeds)], complete=False, num_chunks=config.num_chunks)
    resume = getattr(args, "resume", False) and state_dir is not None
    resumed = resume and checkpointing.latest_step(state_dir) is not None
    if resumed:
        saved, meta = checkpointing.load(state_dir, jax.eval_shape(lambda: state))
        if meta["result"]["config"] != result["config"]:
            raise checkpointing.CheckpointError(
                f"{str(state_dir)!r} holds a run of other settings; resume it with the settings it was started "
                "with, or remove the folder to start again")
        state = jax.device_put(saved, jax.tree.map(lambda x: x.sharding, state))
        record = dict(at_env_steps=meta["result"]["steps"][-1], versions=result["versions"], compile_s=compile_s)
        result = meta["result"] | {"resumes": meta["result"].get("resumes", []) + [record]}
        print(f"{task:>12} {algo:>6}: resumed at {record['at_env_steps']} steps", flush=True)
    store = None
    if state_dir is not None and (getattr(args, "checkpoint", False) or resume):
        if not resumed and state_dir.exists():  # a fresh start: no stale state to mix in
            shutil.rmtree(state_dir)
        store = checkpointing.Checkpointer(state_dir, keep=1)
    done_before = len(result["steps"])
    for i in range(done_before, config.num_chunks):
        if getattr(args, "max_chunks", 0) and i - done_before >= args.max_chunks:
            break
        chunk_start = time.perf_counter()
        state, metrics = jax.block_until_ready(chunk(state, hp))
        result["run_s"] += time.perf_counter() - chunk_start  # the chunks only: not restoring, nor saving
        result["steps"].append(int(np.asarray(metrics.env_steps)[0]))
        for seed, value in enumerate(np.asarray(metrics.eval_return).tolist()):
            result["returns"][seed].append(value)
        result["complete"] = i + 1 == config.num_chunks
        save(result)
        if store is not None and not result["complete"]:
            store.save(state, {"result": result})
        print(f"{task:>12} {algo:>6}: {result['steps'][-1]:>8} steps  return {np.mean(metrics.eval_return):8.1f}  "
              f"{result['run_s']:6.0f} s", flush=True)
    if store is not None:
        store.close()
    if result["complete"]:
        save_policies(state)
        if state_dir is not None and state_dir.exists():
            shutil.rmtree(state_dir)
    if getattr(args, "reward_terms", False) and result["complete"]:
        result["final_terms"] = final_terms(trainer, state.actor_params, state.obs_stats, args.seeds)
        save(result)
        _print_terms(task, algo, result["final_terms"])
    return result


def _print_terms(task: str, algo: str, terms: dict[str, list[float]]) -> None:
    for name, per_seed in terms.items():
        print(f"{task:>12} {algo:>6}: final {name:>16} per seed " + " ".join(f"{v:9.1f}" for v in per_seed),
              flush=True)


def _policies(state) -> dict:
    return {"actor": state.actor_params, "obs_stats": state.obs_stats}


def save_policies(path: Path, state) -> None:
    """Every seed's final actor parameters and observation statistics (orbax, stacked over seeds)."""
    import orbax.checkpoint as ocp

    with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
        checkpointer.save(path.resolve(), args=ocp.args.StandardSave(jax.device_get(_policies(state))), force=True)


def terms_from_policies(run_file: Path, policy_dir: Path) -> dict[str, list[float]]:
    """``final_terms`` of a finished run, from its saved policies: the trainer is rebuilt from the
    run file's config and the policies are read into the shapes of its state's, stacked over seeds."""
    import orbax.checkpoint as ocp

    result = json.loads(run_file.read_text())
    trainer = make_trainer(Config.from_dict(result["config"]))
    seeds = len(result["returns"])
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds))
    abstract = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), keys, trainer.config.hyperparams())
    with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
        saved = checkpointer.restore(policy_dir.resolve(), args=ocp.args.StandardRestore(_policies(abstract)))
    return final_terms(trainer, saved["actor"], saved["obs_stats"], seeds)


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
    out = jax.jit(jax.vmap(terms))(actor_params, obs_stats, keys)  # every leaf stacked over seeds
    return {k: np.asarray(v).tolist() for k, v in out.items()}


def add_terms_from_policies(out: Path) -> None:
    """``final_terms`` (with this machine's versions as ``final_terms_versions``) for each
    finished run file that has a policy folder and no terms."""
    for run_file in sorted((out / "runs").glob("*.json")):
        result = json.loads(run_file.read_text())
        policies = run_file.with_name(run_file.stem + "-policy")
        if not result.get("complete") or "final_terms" in result or not policies.is_dir():
            continue
        result["final_terms"] = terms_from_policies(run_file, policies)
        result["final_terms_versions"] = versions()
        run_file.write_text(json.dumps(result))
        _print_terms(result["task"], result["algo"], result["final_terms"])


def _cell(run: dict) -> str:
    """Final evaluation return, mean +- std over seeds; a run cut short says where it stopped."""
    finals = [curve[-1] for curve in run["returns"]]
    text = f"{np.mean(finals):.0f} +- {np.std(finals):.0f}"
    return text if run.get("complete", True) else f"{text} (partial: {run['steps'][-1]} steps)"


def report(out: Path) -> str:
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    with (out / "returns.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "algo", "seed", "env_steps", "eval_return"])
        for r in runs:
            for seed, curve in enumerate(r["returns"]):
                for step, value in zip(r["steps"], curve):
                    writer.writerow([r["task"], r["algo"], seed, step, f"{value:.3f}"])
    lines = ["| task | steps | seeds | ZOSPI (ours) | TD3 (ours) | ZOSPI (paper) | TD3 (paper) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for task in TASKS:
        mine = {r["algo"]: r for r in runs if r["task"] == task}
        if not mine:
            continue
        cell = {a: _cell(mine[a]) if a in mine else "not run" for a in ("zospi", "td3")}
        any_run = max(mine.values(), key=lambda r: r["steps"][-1])
        lines.append(f"| {task} | {any_run['steps'][-1]} | {len(any_run['returns'])} | {cell['zospi']} | {cell['td3']} "
                     f"| {PAPER[task][0]} | {PAPER[task][1]} |")
    table = "\n".join(lines) + "\n"
    (out / "table.md").write_text(table)
    try:
        from zospi_jax.plotting import plot_curves
    except ImportError:
        return table
    for task in {r["task"] for r in runs}:
        mine = [r for r in runs if r["task"] == task]
        longest = max(mine, key=lambda r: len(r["steps"]))
        plot_curves({r["algo"]: r["returns"] for r in mine}, np.asarray(longest["steps"]), out / f"curves-{task}.png",
                    title=f"{task} (Brax/MJX)")
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--algos", nargs="+", default=["zospi", "td3"], choices=sorted(ALGO_SETTINGS))
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--eval-every", type=int, default=0, help="default: steps / 10")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--num-envs", type=int, default=0,
                        help="envs per agent, with as many updates per vectorised step "
                             f"(default: SETTINGS' {SETTINGS['num_envs']}). "
                             "MJX physics is latency-bound on a GPU (H100: a vectorised hopper step took about 8 ms "
                             "at 1 env and 14 ms at 1024, docs/benchmarks.md), so wider runs take fewer sequential "
                             "steps; it must divide the evaluation interval (e.g. 8, 40, 48 at 300k steps)")
    parser.add_argument("--smoke", action="store_true", help="tiny networks and 8-step episodes (tests)")
    parser.add_argument("--reward-terms", action="store_true",
                        help="after a finished run, one more evaluation of the final policies taken apart: episode "
                             "length, each brax reward term (survival, forward, control...) and forward distance, "
                             "saved as final_terms in the run file (one more compile)")
    parser.add_argument("--terms-from-policies", action="store_true",
                        help="compute final_terms (as --reward-terms does) for every finished run in --out/runs that "
                             "has saved policies and no terms yet, on this machine, then rebuild the report")
    parser.add_argument("--checkpoint", action="store_true",
                        help="after every chunk, save all seeds' whole training state (replay buffer included: about "
                             "0.1 GB per seed for hopper at the default 1M buffer) in runs/<task>-<algo>-state/, so "
                             "that --resume can continue the run if this call stops; removed when the run finishes")
    parser.add_argument("--resume", action="store_true",
                        help="continue each unfinished run from its runs/<task>-<algo>-state/ checkpoint (exactly: the "
                             "same settings are required), start the others, skip finished ones; keeps checkpointing")
    parser.add_argument("--max-chunks", type=int, default=0,
                        help="stop each run after this many chunks of this call (0: no limit); with --checkpoint "
                             "a later --resume call goes on from there")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    if args.max_chunks < 0:
        parser.error(f"--max-chunks must be >= 0, got {args.max_chunks}")
    if args.terms_from_policies:
        add_terms_from_policies(args.out)
        args.report_only = True
    if not args.report_only:  # the curve's x-axis is the chunk grid: it must land exactly on --steps
        for task, algo in ((t, a) for t in args.tasks for a in args.algos):
            c = config_for(task, algo, args)
            if c.eval_every % c.num_envs or c.total_steps % c.eval_every:
                parser.error(f"{task}/{algo}: the evaluation interval ({c.eval_every} steps) must be a multiple of "
                             f"num_envs ({c.num_envs}) and divide --steps ({c.total_steps})")
    (args.out / "runs").mkdir(parents=True, exist_ok=True)
    if not args.report_only:  # a rebuilt report keeps the record of the machine that trained (each run file has its own)
        (args.out / "versions.json").write_text(json.dumps({"versions": versions(), "args": vars(args) | {"out": str(args.out)}},
                                                           indent=2, default=str))
        for task in args.tasks:
            for algo in args.algos:
                path = args.out / "runs" / f"{task}-{algo}.json"
                policies = args.out / "runs" / f"{task}-{algo}-policy"
                if args.resume and path.is_file() and json.loads(path.read_text()).get("complete"):
                    print(f"{task:>12} {algo:>6}: finished before, skipped (--resume)", flush=True)
                    continue
                try:
                    result = run(task, algo, args, save=lambda r, path=path: path.write_text(json.dumps(r)),
                                 save_policies=lambda s, policies=policies: save_policies(policies, s),
                                 state_dir=args.out / "runs" / f"{task}-{algo}-state")
                except checkpointing.CheckpointError as err:
                    parser.exit(2, f"{parser.prog}: error: {task}/{algo}: {err}\n")
                print(f"{task:>12} {algo:>6}: final {np.mean([c[-1] for c in result['returns']]):8.1f}  "
                      f"compile {result['compile_s']:.0f} s  run {result['run_s']:.0f} s", flush=True)
    print(report(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
