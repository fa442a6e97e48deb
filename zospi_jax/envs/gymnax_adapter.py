"""gymnax environments behind brax's ``Env`` interface (``gymnax/<name>`` in the registry).

This module registers them and imports nothing heavy; the adapter class, ``GymnaxEnv``, is in
``gymnax_env`` and imported when a task is first built.

A gymnax env is a pair (env, params) with ``reset_env(key, params)`` and
``step_env(key, state, action, params)``. ``GymnaxEnv`` keeps the params, threads gymnax's
PRNG key through ``state.info["key"]`` and keeps gymnax's own state in
``state.pipeline_state``. gymnax folds its time limit (``params.max_steps_in_episode``) into
``done``; here ``done`` is only termination (``is_terminal`` with the time limit lifted), and
the time limit becomes ``episode_length``, which ``EpisodeWrapper`` marks as truncation, so
the trainer bootstraps through it. gymnax's own ``step`` (with auto-reset) is not used: the
trainer auto-resets and keeps the true final observation.

Written here rather than taken from rejax's ``compat``, which goes the other way (brax to
gymnax).
"""

from __future__ import annotations

GYMNAX_ENVS = ("Pendulum-v1", "MountainCarContinuous-v0")
"""The gymnax tasks registered by default: the continuous-action classic-control suite."""
GYMNAX_FACTS = {"Pendulum-v1": dict(observation_size=3, action_size=1, episode_length=200, action_low=-2.0,
                                    action_high=2.0),
                "MountainCarContinuous-v0": dict(observation_size=2, action_size=1, episode_length=999,
                                                 action_low=-1.0, action_high=1.0)}
"""``zospi envs``' facts of the default tasks with gymnax's default params (``envs.EnvFacts``;
tests/test_registry.py checks them against the built env), so that listing imports no gymnax."""


def register_gymnax(name: str, **register_kwargs) -> None:
    """Registers gymnax's ``name`` as ``gymnax/<name>`` (its settings: ``EnvParams`` fields).

    The time limit and action box are read from the built env (its params), so a setting such
    as ``max_steps_in_episode`` or ``max_torque`` changes them too.
    """
    from .registry import DeferredFactory, EnvFacts, register_env

    def settings():  # the EnvParams fields with their defaults
        import gymnax

        default = gymnax.make(name)[1]
        return {key: getattr(default, key) for key in default.__dataclass_fields__}

    register_kwargs.setdefault("settings", settings)
    if name in GYMNAX_FACTS:
        register_kwargs.setdefault("facts", EnvFacts(**GYMNAX_FACTS[name]))
    register_env(f"gymnax/{name}", DeferredFactory("zospi_jax.envs.gymnax_env:GymnaxEnv", name), episode_length=None,
                 action_low=None, action_high=None, source="gymnax", **register_kwargs)
