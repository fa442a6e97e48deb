"""What a finished run leaves in its folder besides the metrics and checkpoints: the summary,
and the figures (written by ``driver.run``, which saves the final policy itself)."""

from __future__ import annotations

import json
from typing import Any

import jax
import numpy as np

from zospi_jax.analysis import diagnostics
from zospi_jax.envs import describe_env


def summary(result) -> dict[str, Any]:
    """Final figures of a ``driver.RunResult``: last and best evaluation return, wall time, and
    what the env reports about the policy (``diagnostics``: an optimal return, the env's own
    scores; of member 0 for a population, whose per-member finals are listed too)."""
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
    out["env_class"] = type(result.program.trainer.env_info.raw).__name__
    out["env"] = describe_env(result.program.trainer.env_info.raw)
    out.update(diagnostics.summary(result.program.trainer, first_member(result)))
    return out


def first_member(result):
    """Member 0's final state (the state itself for a single run)."""
    if len(result.members) == 1:
        return result.state
    return jax.tree.map(lambda x, a: x if a is None else x[0], result.state, result.program.axes)


def write_run_outputs(result) -> dict[str, Any]:
    """Writes ``learning_curve.png``, the env's own figures (the maze: ``policy.png``) and
    ``summary.json`` into ``result.run_dir``; returns the summary."""
    from zospi_jax.analysis import plotting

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
    diagnostics.write_figures(run_dir, result.program.trainer, first_member(result), f"{config.algo}, seed "
                              f"{config.seed}" + (f": {info['score_text']}" if "score_text" in info else ""))
    (run_dir / "summary.json").write_text(json.dumps(info, indent=2))
    return info
