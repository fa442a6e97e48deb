"""What a finished run leaves in its folder besides the metrics and checkpoints: the summary,
the figures and the final parameters (written by ``driver.run``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from zospi_jax.evaluation import maze_nearest_region_fraction, maze_policy_grid


def summary(result) -> dict[str, Any]:
    """Final figures of a ``driver.RunResult``: last and best evaluation return, wall time, and
    on the maze its optimal return and the nearest-region score (of member 0 for a population,
    whose per-member finals are listed too)."""
    config = result.members[0]
    metrics = result.metrics
    out: dict[str, Any] = {
        "env": config.env, "algo": config.algo, "seed": config.seed,
        "env_steps": int(metrics["env_steps"][0, -1]),
        "final_eval_return": float(metrics["eval_return"][0, -1]),
        "best_eval_return": float(np.max(metrics["eval_return"][0])),
        "wall_time_s": float(metrics["wall_time"][-1]),
        "train_s": float(result.train_s),
        "compile_s": float(result.compile_s),
    }
    if len(result.members) > 1:
        out["members"] = [{"seed": m.seed, "final_eval_return": float(metrics["eval_return"][i, -1]),
                           "best_eval_return": float(np.max(metrics["eval_return"][i])),
                           "nonfinite": result.nonfinite[i]} for i, m in enumerate(result.members)]
    if config.env == "four_solution_maze":
        trainer = result.program.trainer
        out["optimal_return"] = trainer.env_info.raw.optimal_return()
        out["nearest_region_fraction"] = maze_nearest_region_fraction(trainer, first_member(result))
    return out


def first_member(result):
    """Member 0's final state (the state itself for a single run)."""
    if len(result.members) == 1:
        return result.state
    return jax.tree.map(lambda x, a: x if a is None else x[0], result.state, result.program.axes)


def write_run_outputs(result) -> dict[str, Any]:
    """Writes ``learning_curve.png``, on the maze ``policy.png``, ``params/`` and ``summary.json``
    into ``result.run_dir``; returns the summary."""
    from zospi_jax import plotting

    config, run_dir = result.members[0], result.run_dir
    info = summary(result)
    if len(result.members) == 1:
        title = f"{config.algo} on {config.env} (seed {config.seed})"
        curve = {k: result.metrics[k][0] for k in ("env_steps", "eval_return", "eval_return_std")}
        plotting.plot_learning_curve(curve, run_dir / "learning_curve.png", title=title,
                                     optimal_return=info.get("optimal_return"))
    else:
        plotting.plot_curves({config.algo: list(result.metrics["eval_return"])}, result.metrics["env_steps"][0],
                             run_dir / "learning_curve.png", optimal_return=info.get("optimal_return"),
                             title=f"{config.algo} on {config.env}, {len(result.members)} members")
    if config.env == "four_solution_maze":
        trainer = result.program.trainer
        maze = trainer.env_info.raw
        positions, actions, values = maze_policy_grid(trainer, first_member(result))
        plotting.plot_maze_policy(
            run_dir / "policy.png", positions, actions, values, np.asarray(maze.regions), maze.size,
            f"{config.algo}, seed {config.seed}: nearest region from "
            f"{100 * info['nearest_region_fraction']:.0f}% of starts")
    save_params(run_dir / "params", result.state)
    save_policy(run_dir / "policy", result.state)
    (run_dir / "summary.json").write_text(json.dumps(info, indent=2))
    return info


def policy_tree(state) -> dict:
    """What a policy needs besides its config: the actor's parameters and the observation
    statistics (stacked over members for a population)."""
    return {"actor": state.actor_params, "obs_stats": state.obs_stats}


def save_policy(path: Path, state) -> None:
    """The final policy (``policy_tree``) with orbax, stacked over members for a population."""
    import orbax.checkpoint as ocp

    with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
        checkpointer.save(Path(path).resolve(), args=ocp.args.StandardSave(jax.device_get(policy_tree(state))),
                          force=True)


def load_policy_tree(path: Path, abstract_state) -> dict:
    """Reads ``save_policy``'s files into the shapes of ``abstract_state``'s policy tree."""
    import orbax.checkpoint as ocp

    with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
        return checkpointer.restore(Path(path).resolve(),
                                    args=ocp.args.StandardRestore(policy_tree(abstract_state)))


def save_params(path: Path, state) -> None:
    """Final actor and critic parameters (and their targets) with orbax."""
    import orbax.checkpoint as ocp

    params = {"actor": state.actor_params, "actor_target": state.actor_target,
              "critic": state.critic_params, "critic_target": state.critic_target}
    ocp.PyTreeCheckpointer().save(Path(path).resolve(), jax.device_get(params), force=True)
