"""``zospi eval``: greedy episodes of a saved policy, on its env or another of the same sizes."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np

from zospi_jax.envs import DeferredFactory, EnvError, EnvInfo, env_names, make_env, wrap_env
from zospi_jax.storage.policy import PolicyError, SavedPolicy, read_policy


def env_for(saved: SavedPolicy, name: str | None = None) -> EnvInfo:
    """The env ``saved`` runs on: its run's, or ``name`` (built with the run's env settings),
    refused unless its observation and action sizes are the policy's."""
    config = saved.config
    name = name or config.env
    env_object = name == config.env and name not in env_names() and saved.env is not None  # the run trained on one
    try:
        if env_object and saved.env.get("import_path"):
            info = _env_object(saved.env["import_path"], config)
        else:
            info = make_env(name, env_kwargs=config.env_settings if name == config.env else {},
                            backend=config.backend, episode_length=config.episode_length)
    except EnvError as err:
        if env_object:
            raise PolicyError(f"{err}; the run trained on an env object of class {saved.env.get('class')} that has "
                              "no import path (a class defined in __main__ or in a function): pass an env of "
                              "the same sizes with --env, or register it (envs.register_env)") from None
        raise PolicyError(str(err)) from None
    sizes = (info.observation_size, info.env.action_size)
    if sizes != (saved.observation_size, saved.action_size):
        raise PolicyError(
            f"env {name!r} has observations of size {sizes[0]} and actions of size {sizes[1]}, but the policy in "
            f"{str(saved.path)!r} takes {saved.observation_size} and gives {saved.action_size}")
    return info


def _env_object(import_path: str, config) -> EnvInfo:
    """The env object a run trained on, rebuilt from its class's import path (``module:QualName``)
    with no arguments beyond the run's ``env_kwargs``; a class that cannot be so built is one
    ``EnvError`` naming it."""
    try:
        kind = DeferredFactory(import_path).target
    except EnvError as err:
        raise EnvError(f"the run's env object: {err}; give --plugin with the module that defines it") from None
    try:
        raw = kind(**config.env_settings)
    except TypeError as err:
        raise EnvError(f"the run's env object {import_path} cannot be built from its env_kwargs ({err}); "
                       "register it (envs.register_env) or pass an env of the same sizes with --env") from None
    warnings.warn(f"the run trained on an env object: rebuilt as {import_path}({', '.join(config.env_kwargs)}), its "
                  "defaults and the run's env_kwargs; one built with other arguments is evaluated as it was only "
                  "once registered (envs.register_env)", UserWarning, stacklevel=3)
    return wrap_env(raw, episode_length=config.episode_length or None)


def evaluate_saved(path: str | Path, *, episodes: int = 64, seed: int = 0, step: int | None = None,
                   member: int | None = None, env: str | None = None, out: str | Path | None = None) -> dict[str, Any]:
    """Runs ``episodes`` greedy episodes (fresh resets drawn from ``seed``) of the policy saved in
    ``path`` and writes the result as JSON.

    Args:
        path: a run or policy folder (``zospi_jax.storage.policy.load_policy``).
        episodes: how many episodes, run in parallel.
        seed: seed of the reset keys.
        step: the checkpoint step of the policy (default: the newest).
        member: the member of a saved population.
        env: evaluate on this registered env instead of the run's (same sizes required).
        out: the JSON file (default ``path/eval.json``).

    Returns:
        The dict written: mean and std of the return and the episode length, every episode's
        return and length, and what was evaluated.

    Raises:
        PolicyError: no usable policy, an env of other sizes, or ``episodes`` < 1.
    """
    if episodes < 1:
        raise PolicyError(f"episodes must be >= 1, got {episodes}")
    saved = read_policy(path, step=step, member=member)
    info = env_for(saved, env)
    act = saved.act_fn()
    from zospi_jax.trainer import greedy_episode_terms

    @jax.jit
    def run(key):
        states = jax.vmap(info.env.reset)(jax.random.split(key, episodes))
        terms = greedy_episode_terms(info.env, act, states, info.episode_length)
        return terms["return"], terms["length"]

    returns, lengths = (np.asarray(x, dtype=float) for x in run(jax.random.PRNGKey(seed)))
    from zospi_jax.storage.provenance import versions

    result = {
        "policy": str(saved.path), "layout": saved.layout, "env": env or saved.config.env,
        "trained_on": saved.config.env, "env_steps": saved.env_steps, "member": member, "episodes": episodes,
        "seed": seed, "return_mean": float(returns.mean()), "return_std": float(returns.std()),
        "length_mean": float(lengths.mean()), "length_std": float(lengths.std()),
        "returns": returns.tolist(), "lengths": lengths.tolist(), "versions": versions(),
    }
    out = Path(out) if out is not None else Path(path) / "eval.json"
    out.write_text(json.dumps(result, indent=2))
    return result
