"""Figure 2 of the paper: the methods on the Four-Solution-Maze, several seeds, one interaction count.

ZOSPI, ZOSPI-UCB, TD3, DDPG and SAC (every registered algorithm) are this project's trainers; the seeds of each run as ONE
vmapped population through the run driver (``zospi_jax.run.driver.run``; seed i uses
``PRNGKey(i)``, so member i equals ``zospi train --algo A --seed i`` with the same settings).
sac-brax and ppo-brax are brax's own trainers (``brax.training.agents.sac`` / ``ppo``) run on this
project's maze through its brax ``Env`` interface, one seed after another (their training
loops are Python loops around ``pmap``, not vmappable). Every method gets the same number of
environment interactions and is evaluated with the same greedy score: the mean undiscounted
return of deterministic episodes from uniform random starts.

    # the paper's setting (300k interactions, 5 seeds): wants a GPU
    python -m experiments.maze_experiment --out results/maze
    # the smallest setting (CI): tiny networks on an 8x8 maze
    python -m experiments.maze_experiment --out /tmp/maze --smoke --total-steps 2000 --eval-every 1000 --seeds 2

Methods can be run in separate commands into the same folder (``--methods sac-brax ppo-brax``); each
writes ``runs/<method>.*`` and the report (CSV, figures, table) is rebuilt from every method
found there (``--report-only`` rebuilds it without training). Outputs in ``--out``:

* ``returns.csv``: tidy rows ``method, seed, env_steps, eval_return``;
* ``learning_curves.png``: mean over seeds, half a standard deviation shaded (Fig. 2b);
* ``policies.png``: seed 0's greedy actions on a grid of starts over its value (Fig. 2c-h);
* ``table.md``: final return, nearest-region fraction (mean +- std over seeds), wall time;
* ``versions.json``: the arguments, library versions, device and matmul precision;
* ``runs/<method>-policy/`` (this project's methods): every seed's final policy, one
  ``zospi_jax.storage.policy`` folder (``zospi eval runs/zospi-policy --member SEED``).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import tyro
import yaml

from zospi_jax.envs.maze import FourSolutionMaze
from zospi_jax.envs.maze_drawing import draw_policy
from experiments.common import ScriptError, progress_bar
from zospi_jax import Config
from zospi_jax.analysis import outputs
from zospi_jax.run import driver
from zospi_jax.algos import algorithm_names
from zospi_jax.config import ConfigError, coerce_values, merge_layers
from zospi_jax.run.brax_compat import install as install_brax_compat
from zospi_jax.analysis.evaluation import greedy_policy, greedy_value
from zospi_jax.storage.provenance import versions

PROJECT_METHODS = algorithm_names()
"""This project's algorithms: every registered one (``zospi algos``)."""
BRAX_METHODS = ("sac-brax", "ppo-brax")
METHODS = PROJECT_METHODS + BRAX_METHODS
_NAMES = {"zospi": "ZOSPI", "zospi_ucb": "ZOSPI-UCB", "td3": "TD3", "ddpg": "DDPG", "sac": "SAC",
          "sac-brax": "SAC (brax)", "ppo-brax": "PPO (brax)"}
LABELS = {method: _NAMES.get(method, method) for method in METHODS}
# brax PPO collects unroll_length * batch_size * num_minibatches interactions per update; with
# these values that is 1000, so any eval_every that is a multiple of 1000 is hit exactly.
PPO_SHAPE = dict(num_envs=20, unroll_length=10, batch_size=20, num_minibatches=5)
PPO_STEPS_PER_UPDATE = PPO_SHAPE["unroll_length"] * PPO_SHAPE["batch_size"] * PPO_SHAPE["num_minibatches"]
SMOKE = dict(env_kwargs={"size": 8}, actor_hidden=(16,), critic_hidden=(16,), batch_size=32, n_local=4, n_global=4,
             updates_per_step=1, start_steps=400, eval_episodes=8, ensemble_size=3)


@dataclass(frozen=True)
class Args:
    """The maze experiment's settings."""

    out: Path = Path("results/maze")
    """Results folder (created; existing runs/<method>.* of other methods are kept)."""
    total_steps: int = 300_000
    """Environment interactions per seed, the same for every method (paper: 300k)."""
    seeds: int = 5
    """Seeds per method (first_seed .. first_seed + seeds - 1)."""
    first_seed: int = 0
    """The first seed: lets more seeds of a method run later, into another folder."""
    more_seeds: tuple[Path, ...] = ()
    """Results folders whose runs/ hold further seeds of methods in --out (made with
    --first-seed); the report appends them as more seeds (wall times add up)."""
    eval_every: int = 10_000
    """Interactions between evaluations; must divide total_steps and be a multiple of 1000."""
    methods: tuple[str, ...] = METHODS
    """Which methods to train: this project's algorithms (zospi, zospi_ucb, td3, ddpg, sac, ...: ``zospi
    algos``) and brax's own trainers sac-brax, ppo-brax."""
    smoke: bool = False
    """Tiny networks and candidate sets on an 8x8 maze (for CI), instead of the defaults."""
    grid: int = 16
    """Start states per side of the grid for the policy panel and the nearest-region score."""
    report_only: bool = False
    """Rebuild the CSV, figures and table from runs/ without training."""
    figures: bool = True
    """Draw the two figures (needs matplotlib); --no-figures writes the CSV and the table only,
    and a later --report-only run where matplotlib is installed draws them from runs/."""
    ucb_settings: tuple[str, ...] = ()
    """Config fields or zospi_ucb's settings as FIELD=VALUE (e.g. phi=2.0 ensemble_size=10 mask_prob=0.5,
    the best setting of experiments/sweeps/maze_ucb.yaml); the other methods keep the defaults."""
    matmul_precision: str = "highest"
    """jax_default_matmul_precision for every method (float32 matmuls, no TF32 on GPUs)."""
    compilation_cache: Path | None = None
    """A folder for jax's persistent compilation cache: brax's trainers compile afresh for every
    seed, and with the cache the seeds after the first load the same programs from disk."""

    @property
    def seed_ids(self) -> range:
        """The seeds this call trains: first_seed .. first_seed + seeds - 1."""
        return range(self.first_seed, self.first_seed + self.seeds)


ArgsError = ScriptError


def check_args(args: Args) -> None:
    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown:
        raise ArgsError(f"--methods: unknown {', '.join(unknown)}; choose from {', '.join(METHODS)}")
    if args.first_seed < 0:
        raise ArgsError(f"--first-seed must be >= 0, got {args.first_seed}")
    for name in ("total_steps", "seeds", "eval_every", "grid"):
        if getattr(args, name) <= 0:
            raise ArgsError(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    ucb_settings(args)
    if args.total_steps % args.eval_every or args.eval_every % PPO_STEPS_PER_UPDATE:
        raise ArgsError(f"--eval-every ({args.eval_every}) must divide --total-steps ({args.total_steps}) "
                        f"and be a multiple of {PPO_STEPS_PER_UPDATE} (brax PPO's interactions per update)")


def maze_settings(args: Args) -> dict[str, Any]:
    return dict(SMOKE) if args.smoke else {}


def ucb_settings(args: Args) -> dict[str, Any]:
    """``--ucb-settings`` as checked and coerced Config values."""
    values = {}
    for item in args.ucb_settings:
        field, sep, value = item.partition("=")
        if not sep or not field:
            raise ArgsError(f"--ucb-settings: {item!r} is not FIELD=VALUE")
        values[field] = yaml.safe_load(value)
    try:
        checked = coerce_values({"algo": "zospi_ucb", **values})  # zospi_ucb's own settings fold into algo_kwargs
    except ConfigError as err:
        raise ArgsError(f"--ucb-settings: {err}") from None
    checked.pop("algo")
    return checked


def project_config(args: Args, algo: str) -> Config:
    """This project's config for ``algo``: the Config defaults (or SMOKE) at the given step count,
    with ``--ucb-settings`` for zospi_ucb."""
    extra = ucb_settings(args) if algo == "zospi_ucb" else {}
    base = coerce_values(dict(algo=algo, total_steps=args.total_steps, eval_every=args.eval_every, **maze_settings(args)))
    return Config.from_dict(merge_layers(base, extra), drop_foreign=True)


def make_maze(args: Args) -> FourSolutionMaze:
    return FourSolutionMaze(**Config.from_dict(maze_settings(args), drop_foreign=True).env_settings)


# --- scores shared by every method ---------------------------------------------------------------
def nearest_region_fractions(maze: FourSolutionMaze, policy_apply: Callable, params_stack: Any,
                             points_per_side: int) -> np.ndarray:
    """``FourSolutionMaze.nearest_region_fraction`` for every seed's policy in one vmapped call.

    Args:
        maze: the maze.
        policy_apply: (params, obs [2]) -> greedy action [2].
        params_stack: the seeds' policy parameters stacked on a leading axis.
        points_per_side: the start grid's side.

    Returns:
        [seeds] fractions of grid starts whose greedy rollout ends in the nearest region.
    """
    starts = maze.start_grid(points_per_side)
    nearest = jax.vmap(maze.nearest_region)(starts)

    def one(params):
        _, final = maze.rollout(functools.partial(policy_apply, params), starts)
        return jnp.mean(jax.vmap(maze.region_index)(final) == nearest)

    return np.asarray(jax.jit(jax.vmap(one))(params_stack))


def greedy_returns_on_grid(maze: FourSolutionMaze, policy: Callable, points_per_side: int) -> np.ndarray:
    """Monte-Carlo value of a greedy policy: its return from every grid start."""
    returns, _ = jax.jit(lambda p: maze.rollout(policy, p))(maze.start_grid(points_per_side))
    return np.asarray(returns)


# --- this project's methods: all seeds in one vmapped call ------------------------------------------
def run_project_method(args: Args, algo: str, maze: FourSolutionMaze, bar=None) -> dict[str, Any]:
    """Every seed of ``algo`` as one population through the run driver; ``bar``
    (``common.progress_bar``) advances with every chunk."""
    config = project_config(args, algo)
    members = [config.replace(seed=int(s)) for s in args.seed_ids]
    run_dir = args.out / "runs" / algo  # the driver's folder: config, metrics, the seeds' final policies
    if run_dir.exists():
        shutil.rmtree(run_dir)
    start = time.perf_counter()
    last = [0]

    def on_chunk(report: driver.ChunkReport) -> None:
        if bar is not None:
            bar.update(report.env_steps - last[0])
            bar.set_postfix(method=algo, eval_return=f"{np.mean(report.metrics['eval_return']):.0f}", refresh=False)
        last[0] = report.env_steps

    out = driver.run(members, run_dir=run_dir, checkpoint=False, write_outputs=False, progress=False,
                     on_chunk=on_chunk)
    wall = time.perf_counter() - start
    states = out.state if len(members) > 1 else jax.tree.map(lambda x: x[None], out.state)
    trainer = out.program.trainer
    fractions = nearest_region_fractions(maze, trainer.nets.actor.apply, states.actor_params, args.grid)
    first = outputs.first_member(out)
    positions, actions, values = maze.policy_grid(greedy_policy(trainer, first), greedy_value(trainer, first),
                                                  args.grid)
    return dict(
        steps=out.metrics["env_steps"][0], returns=out.metrics["eval_return"],
        fractions=fractions, wall_time=wall, positions=positions, actions=actions, values=values,
        value_label="mean_k Q_k(s, pi(s))", config=config.to_dict(),
    )


# --- brax's SAC and PPO: one seed after another ---------------------------------------------------
def brax_settings(args: Args, method: str, maze: FourSolutionMaze) -> dict[str, Any]:
    """Keyword arguments of brax's ``train`` for ``method``: sized like our methods."""
    ours = project_config(args, "zospi")
    evals = args.total_steps // args.eval_every + 1
    common = dict(num_timesteps=args.total_steps, episode_length=maze.episode_length, num_evals=evals,
                  num_eval_envs=ours.eval_episodes, deterministic_eval=True, discounting=ours.gamma,
                  normalize_observations=False)
    if method == "sac-brax":
        from brax.training.agents.sac import networks as sac_networks

        return dict(common, num_envs=ours.num_envs, batch_size=ours.batch_size, learning_rate=ours.critic_lr,
                    grad_updates_per_step=ours.updates_per_step, min_replay_size=ours.start_steps,
                    max_replay_size=ours.replay_capacity, tau=ours.tau, reward_scaling=1.0,
                    network_factory=functools.partial(sac_networks.make_sac_networks,
                                                      hidden_layer_sizes=ours.critic_hidden))
    from brax.training.agents.ppo import networks as ppo_networks

    return dict(common, **PPO_SHAPE, num_updates_per_batch=4, learning_rate=3e-4, entropy_cost=1e-3,
                gae_lambda=0.95, clipping_epsilon=0.2, reward_scaling=0.1,
                network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                                  policy_hidden_layer_sizes=ours.actor_hidden,
                                                  value_hidden_layer_sizes=ours.critic_hidden))


def run_brax_method(args: Args, method: str, maze: FourSolutionMaze) -> dict[str, Any]:
    install_brax_compat()
    if method == "sac-brax":
        from brax.training.agents.sac.train import train as brax_train
    else:
        from brax.training.agents.ppo.train import train as brax_train
    settings = brax_settings(args, method, maze)
    curves, params, wall = [], [], 0.0
    make_policy = None
    for seed in args.seed_ids:
        points: list[tuple[int, float]] = []
        start = time.perf_counter()
        make_policy, seed_params, _ = brax_train(
            maze, seed=seed, progress_fn=lambda step, m: points.append((int(step), float(m["eval/episode_reward"]))),
            **settings)
        wall += time.perf_counter() - start
        curves.append(points)
        params.append(seed_params)
    steps = np.array([s for s, _ in curves[0]])
    returns = np.array([[r for _, r in c] for c in curves])
    params_stack = jax.tree.map(lambda *x: jnp.stack(x), *params)

    def policy_apply(p, obs):
        return make_policy(p, deterministic=True)(obs, jax.random.PRNGKey(0))[0]

    fractions = nearest_region_fractions(maze, policy_apply, params_stack, args.grid)
    positions = np.asarray(maze.start_grid(args.grid))
    obs = jax.vmap(maze.obs_from_position)(jnp.asarray(positions))
    actions = np.asarray(jax.vmap(functools.partial(policy_apply, params[0]))(obs))
    if method == "ppo-brax":
        network = settings["network_factory"](maze.observation_size, maze.action_size)
        values = np.asarray(network.value_network.apply(params[0][0], params[0][2], obs))
        value_label = "PPO's V(s)"
    else:
        # brax's SAC returns only the policy's parameters, so its Q is out of reach: show the
        # greedy policy's own return from each start instead.
        values = greedy_returns_on_grid(maze, functools.partial(policy_apply, params[0]), args.grid)
        value_label = "greedy return from s (SAC's Q is not returned)"
    return dict(steps=steps, returns=returns, fractions=fractions, wall_time=wall, positions=positions,
                actions=actions, values=values, value_label=value_label,
                config={k: v for k, v in settings.items() if k != "network_factory"})


# --- files -----------------------------------------------------------------------------------
def _setting(args: Args) -> dict[str, Any]:
    """What makes runs comparable: runs made with another setting are left out of a report."""
    return dict(total_steps=args.total_steps, eval_every=args.eval_every, smoke=args.smoke, grid=args.grid)


def save_run(out: Path, method: str, run: dict[str, Any], args: Args) -> None:
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    np.savez(runs / f"{method}.npz", **{k: run[k] for k in ("steps", "returns", "fractions", "positions",
                                                            "actions", "values")})
    (runs / f"{method}.json").write_text(json.dumps(
        {"wall_time_s": run["wall_time"], "value_label": run["value_label"], "setting": _setting(args),
         "first_seed": args.first_seed,
         "versions": versions(), "matmul_precision": args.matmul_precision, "settings": run["config"]},
        indent=2, default=str))


def load_runs(out: Path, args: Args) -> dict[str, dict[str, Any]]:
    runs = {}
    for method in METHODS:
        arrays, meta = out / "runs" / f"{method}.npz", out / "runs" / f"{method}.json"
        if arrays.is_file() and meta.is_file():
            info = json.loads(meta.read_text())
            if info.get("setting") != _setting(args):
                print(f"[maze] leaving out runs/{method}: made with {info.get('setting')}, not {_setting(args)}",
                      file=sys.stderr)
                continue
            runs[method] = {**dict(np.load(arrays)), **info}
    for folder in args.more_seeds:
        for method, extra in load_runs(folder, dataclasses.replace(args, more_seeds=())).items():
            if method in runs:
                runs[method] = _append_seeds(runs[method], extra, method, folder)
    return runs


def _append_seeds(run: dict[str, Any], extra: dict[str, Any], method: str, folder: Path) -> dict[str, Any]:
    """``run`` with the seeds of ``extra`` (the next seeds of the same method) after its own."""
    expected = run.get("first_seed", 0) + len(run["returns"])
    if extra.get("first_seed", 0) != expected or not np.array_equal(run["steps"], extra["steps"]):
        raise ArgsError(f"--more-seeds {folder}: runs/{method} starts at seed {extra.get('first_seed', 0)} "
                        f"(wanted {expected}) or evaluates at other steps")
    return {**run, "returns": np.concatenate([run["returns"], extra["returns"]]),
            "fractions": np.concatenate([run["fractions"], extra["fractions"]]),
            "wall_time_s": run["wall_time_s"] + extra["wall_time_s"]}


def write_report(out: Path, runs: dict[str, dict[str, Any]], maze: FourSolutionMaze, args: Args) -> None:
    """returns.csv, table.md, versions.json and (with ``args.figures``) the two figures."""
    with (out / "returns.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["method", "seed", "env_steps", "eval_return"])
        for method, run in runs.items():
            for seed, curve in enumerate(run["returns"], start=run.get("first_seed", 0)):
                writer.writerows([method, seed, int(s), float(r)] for s, r in zip(run["steps"], curve))

    optimal = maze.optimal_return()
    lines = [f"Four-Solution-Maze N={int(maze.size)}, {args.total_steps} interactions per seed; "
             f"optimal (nearest-region) return {optimal:.1f}.", "",
             "| method | seeds | final return (mean ± std) | nearest-region fraction (mean ± std) "
             "| wall time, all seeds (s) | device |",
             "| --- | --- | --- | --- | --- | --- |"]
    for method, run in runs.items():
        final, frac = run["returns"][:, -1], run["fractions"]
        lines.append(f"| {LABELS[method]} | {len(final)} | {final.mean():.1f} ± {final.std():.1f} | "
                     f"{frac.mean():.2f} ± {frac.std():.2f} | {run['wall_time_s']:.0f} | "
                     f"{run['versions']['device']} (jax {run['versions']['jax']}) |")
    lines += ["", "Wall time includes compilation; this project's methods train all seeds in one vmapped "
              "call, brax's SAC and PPO one seed after another. Wall times compare only between rows "
              "of the same device."]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "versions.json").write_text(json.dumps(
        {"args": dataclasses.asdict(args),
         "runs": {m: {"versions": r["versions"], "matmul_precision": r["matmul_precision"]} for m, r in runs.items()}},
        indent=2, default=str))
    if args.figures:
        _write_figures(out, runs, maze, args, optimal)


def _write_figures(out: Path, runs: dict[str, dict[str, Any]], maze: FourSolutionMaze, args: Args,
                   optimal: float) -> None:
    import matplotlib.pyplot as plt

    from zospi_jax.analysis import plotting

    # brax evaluates at its own steps (SAC after its prefill too): interpolate every curve onto
    # one grid of evaluation points so that the methods share the x axis.
    grid = np.arange(args.eval_every, args.total_steps + 1, args.eval_every)
    curves = {LABELS[m]: [np.interp(grid, run["steps"], c) for c in run["returns"]] for m, run in runs.items()}
    plotting.plot_curves(curves, grid, out / "learning_curves.png", optimal_return=optimal,
                         title=f"Four-Solution-Maze N={int(maze.size)}, {len(next(iter(runs.values()))['returns'])} seeds")

    cols = min(3, len(runs))
    rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.2 * rows), squeeze=False)
    for ax, (method, run) in zip(axes.ravel(), runs.items()):
        image = draw_policy(
            maze, ax, run["positions"], run["actions"], run["values"],
            f"{LABELS[method]} (seed 0): nearest from {100 * run['fractions'][0]:.0f}%\ncolour: {run['value_label']}")
        fig.colorbar(image, ax=ax, fraction=0.046)
    for ax in axes.ravel()[len(runs):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "policies.png", dpi=110)
    plt.close(fig)


def main(args: Args) -> dict[str, dict[str, Any]]:
    """Trains ``args.methods`` (unless ``report_only``) and rebuilds the report in ``args.out``."""
    check_args(args)
    if args.compilation_cache is not None:
        jax.config.update("jax_compilation_cache_dir", str(args.compilation_cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    with jax.default_matmul_precision(args.matmul_precision):  # for this call only, not the caller's later work
        return _train_and_report(args)


def _train_and_report(args: Args) -> dict[str, dict[str, Any]]:
    maze = make_maze(args)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        bar = progress_bar(len(args.methods) * args.total_steps, "maze")
        for method in args.methods:
            print(f"[maze] {method}: {args.seeds} seeds x {args.total_steps} steps", file=sys.stderr, flush=True)
            if method in PROJECT_METHODS:
                run = run_project_method(args, method, maze, bar)
            else:
                run = run_brax_method(args, method, maze)
                bar.update(args.total_steps)
            save_run(args.out, method, run, args)
            print(f"[maze] {method}: final {run['returns'][:, -1].mean():.1f}, nearest-region "
                  f"{run['fractions'].mean():.2f}, {run['wall_time']:.0f} s", file=sys.stderr, flush=True)
        bar.close()
    runs = load_runs(args.out, args)
    if not runs:
        raise ArgsError(f"no runs in {args.out / 'runs'}: train some methods first")
    write_report(args.out, runs, maze, args)
    return runs


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except ArgsError as err:
        print(f"maze_experiment: error: {err}", file=sys.stderr)
        sys.exit(2)
