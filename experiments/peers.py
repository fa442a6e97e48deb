"""Peer baselines for ``experiments/locomotion.py``: rejax's TD3 and brax's SAC on the same env objects.

Both train on the env that this project's runs use (``envs.make_env(task, backend="mjx").raw``,
brax's own class), for the script's ``--steps`` and ``--seeds`` (seed i uses ``PRNGKey(i)``), and
return the result dict of ``locomotion.run`` (task, algo, settings, versions, compile_s, run_s,
steps, returns[seed][eval], complete, num_chunks), so that the report, the CSV and the
statistics treat every method alike.

* ``td3-rejax``: rejax 0.1.3's TD3 (``REJAX_TD3``), all seeds vmapped as one population
  (``jax.vmap(algo.train)``), run one evaluation interval at a time (rejax's ``train`` continued
  from its own train state) so that a call cut short keeps the curve so far, with
  ``--checkpoint``/``--resume``/``--max-chunks`` as the script's own runs have them. rejax's brax
  wrapper reports the time limit as ``done``, so its TD3 treats truncation as termination.
* ``sac-brax``: ``brax.training.agents.sac.train`` (``SAC_BRAX``). It is not vmappable (it
  ``pmap``s over devices and runs its epochs in a Python loop), so the seeds run one after
  another; the run file is saved after each seed, and ``--resume`` goes on with the next one.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


from zospi_jax.envs import make_env
from zospi_jax.run import brax_compat
from zospi_jax.storage import checkpointing
from zospi_jax.storage.provenance import versions

PEERS = ("td3-rejax", "sac-brax")
# rejax's TD3 matched to this project's TD3 (experiments/locomotion.py's SETTINGS). At width W
# it steps W envs and makes W critic updates per vectorised step (num_epochs=W): one update per
# interaction, as ours.
REJAX_TD3 = dict(
    hidden=(256, 256),  # actor and both critics, ReLU (rejax's default is 64x64 swish)
    batch_size=256,
    learning_rate=3e-4,  # actor and critic (rejax uses one rate for both)
    gamma=0.99,
    tau=0.005,  # per actor update, as ours; see polyak_for: rejax updates its targets less often
    fill_buffer=10_000,  # uniform random actions and no updates for the first 10k steps
    exploration_noise=0.1,  # Gaussian std on [-1, 1] actions, ours too (rejax's default is 0.3)
    target_noise=0.2,
    target_noise_clip=0.5,
    policy_delay=2,
    buffer_size=1_000_000,  # capped at --steps: a buffer that never wraps is the same buffer
    eval_episodes=16,  # greedy episodes per evaluation, as ours
    normalize_observations=False,  # as ours (rejax's default too)
)
# brax's SAC scaled to 300k interactions: brax's tuned MuJoCo configs spend millions of steps
# with 64-128 envs and many updates per step; here it gets the budget and the update ratio of
# this project's runs.
SAC_BRAX = dict(
    hidden=(256, 256),  # policy and Q networks, ReLU (brax's default)
    batch_size=256,  # as ours
    learning_rate=3e-4,  # policy and Q (brax's alpha optimiser is fixed at 3e-4)
    discounting=0.99,  # as ours (brax's default is 0.9, its tuned configs 0.97-0.997)
    tau=0.005,  # target Q averaging per gradient step (brax's default)
    reward_scaling=1.0,  # rewards as the env gives them; the temperature is tuned automatically
    min_replay_size=10_000,  # steps collected before the first update (brax's prefill acts with the
    # initial stochastic policy, not uniformly at random)
    max_replay_size=1_000_000,  # capped at --steps, as for rejax
    normalize_observations=True,  # brax's tuned configs turn it on; ours and rejax's run without
    deterministic_eval=True,  # greedy evaluation (the policy's mean action), as ours
    eval_episodes=16,  # num_eval_envs: one episode each per evaluation, as ours
    action_repeat=1,
)
# Tiny networks, batches and 8-step episodes for the tests (``--smoke``).
SMOKE = dict(hidden=(8,), batch_size=16, fill_buffer=16, min_replay_size=16, buffer_size=256, max_replay_size=256,
             eval_episodes=1, episode_length=8)
NOTES = {"td3-rejax": "rejax's brax wrapper reports the time limit as done, so its TD3 treats truncation as "
                      "termination",
         "sac-brax": "brax's SAC drops time-limit transitions from its critic loss; seeds run one after another"}


class PeerError(ValueError):
    """Settings a peer cannot run (one line, naming the value and what is allowed)."""


def settings_for(task: str, algo: str, args) -> dict:
    """The peer's settings for this call: its table above, ``--smoke``'s sizes, and the script's
    width (``--num-envs``, default 40), steps and evaluation interval."""
    if algo not in PEERS:
        raise PeerError(f"unknown peer {algo!r}; choose one of {', '.join(PEERS)}")
    table = REJAX_TD3 if algo == "td3-rejax" else SAC_BRAX
    settings = dict(table, episode_length=0)
    if args.smoke:
        settings.update({k: v for k, v in SMOKE.items() if k in settings})
        settings["num_envs"] = 2
    else:
        settings["num_envs"] = 40
    if args.num_envs:
        settings["num_envs"] = args.num_envs
    settings.update(task=task, backend="mjx", total_steps=args.steps,
                    eval_every=args.eval_every or args.steps // 10 or 1, seeds=args.seeds)
    for name in ("buffer_size", "max_replay_size"):
        if name in settings:
            settings[name] = min(settings[name], args.steps)
    return json.loads(json.dumps(settings))  # as a run file holds them (lists, not tuples), to compare on resume


def check(settings: dict, algo: str) -> None:
    """Raises ``PeerError`` if the evaluations would not land on the script's grid (every
    ``eval_every`` steps up to ``total_steps``) as far as the peer allows."""
    steps, every, width = settings["total_steps"], settings["eval_every"], settings["num_envs"]
    if algo == "td3-rejax":
        # rejax steps its envs policy_delay times per training iteration.
        unit = width * settings["policy_delay"]
        if every % unit or steps % every:
            raise PeerError(f"td3-rejax: the evaluation interval ({every} steps) must be a multiple of num_envs x "
                            f"policy_delay ({unit}) and divide --steps ({steps})")
        if settings["fill_buffer"] >= steps:
            raise PeerError(f"td3-rejax: fill_buffer ({settings['fill_buffer']}) must be below --steps ({steps})")
    else:
        prefill = -(-settings["min_replay_size"] // width) * width
        evals = steps // every
        if prefill >= steps or steps % every or (steps - prefill) % (evals * width):
            raise PeerError(f"sac-brax: --steps ({steps}) less its prefill ({prefill} steps) must split into "
                            f"{evals} evaluation intervals of whole vectorised steps of {width} envs")


def polyak_for(settings: dict) -> float:
    """rejax's target-network weight. rejax averages its targets once per training iteration,
    after W actor updates at width W (ours: after every actor update), so one rejax average
    with ``0.995 ** W`` moves the targets as far as W averages with tau 0.005 do."""
    return (1.0 - settings["tau"]) ** settings["num_envs"]


class _Checkpointed(NamedTuple):
    """A rejax train state as ``checkpointing.Checkpointer`` saves it (named by ``env_steps``)."""

    env_steps: jax.Array
    state: Any


def _rejax_td3(settings: dict):
    """rejax's TD3 on the project's env object, wrapped as ``brax.envs.create`` wraps it for rejax
    (``EpisodeWrapper``, ``AutoResetWrapper``, rejax's ``Brax2GymnaxEnv``), with matched networks
    (rejax's ``create_agent`` hard-codes 64x64 swish) and a 16-episode evaluation, built for one
    evaluation interval: ``train`` continued from its train state runs one chunk."""
    import flax.linen as nn
    from brax.envs.wrappers.training import AutoResetWrapper, EpisodeWrapper
    from rejax import TD3
    from rejax.compat.brax2gymnax import Brax2GymnaxEnv
    from rejax.evaluate import evaluate
    from rejax.networks import DeterministicPolicy, QNetwork

    hidden = tuple(settings["hidden"])

    class TD3Matched(TD3):
        @classmethod
        def create_agent(cls, config, env, env_params):
            space = env.action_space(env_params)
            actor = DeterministicPolicy(int(np.prod(space.shape)), (space.low, space.high),
                                        hidden_layer_sizes=hidden, activation=nn.relu)
            return {"actor": actor, "critic": QNetwork(hidden_layer_sizes=hidden, activation=nn.relu)}

    info = make_env(settings["task"], backend=settings["backend"], episode_length=settings["episode_length"])
    env = Brax2GymnaxEnv(AutoResetWrapper(EpisodeWrapper(info.raw, info.episode_length, 1)))
    episodes = settings["eval_episodes"]

    def eval_callback(algo, ts, rng):
        _, returns = evaluate(algo.make_act(ts), rng, env, algo.env_params, episodes, info.episode_length)
        return jnp.mean(returns)

    algo = TD3Matched.create(
        env=env, num_envs=settings["num_envs"], num_epochs=settings["num_envs"], total_timesteps=settings["eval_every"],
        eval_freq=settings["eval_every"], skip_initial_evaluation=True, batch_size=settings["batch_size"],
        buffer_size=settings["buffer_size"], fill_buffer=settings["fill_buffer"],
        learning_rate=settings["learning_rate"],
        gamma=settings["gamma"], polyak=polyak_for(settings), exploration_noise=settings["exploration_noise"],
        target_noise=settings["target_noise"], target_noise_clip=settings["target_noise_clip"],
        policy_delay=settings["policy_delay"], normalize_observations=settings["normalize_observations"])
    return algo.replace(eval_callback=eval_callback)


def run_rejax_td3(task: str, args, save=lambda result: None, state_dir: Path | None = None,
                  run_file: Path | None = None) -> dict:
    """All seeds of rejax's TD3 on ``task``, vmapped, one evaluation interval per compiled call,
    saved (``save``) after each; ``--checkpoint``/``--resume``/``--max-chunks`` as in
    ``locomotion.run`` (the whole population state, replay buffers included, in ``state_dir``;
    ``run_file`` is not read: the checkpoint holds the result so far)."""
    del run_file
    settings = settings_for(task, "td3-rejax", args)
    check(settings, "td3-rejax")
    num_chunks = settings["total_steps"] // settings["eval_every"]
    base = dict(task=task, algo="td3-rejax", settings=settings, versions=versions(), note=NOTES["td3-rejax"],
                num_chunks=num_chunks)
    try:
        algo = _rejax_td3(settings)
    except ImportError as error:  # a missing wheel: the table says so instead of a crash
        return _not_run(base, error, save)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(args.seeds))
    start = time.perf_counter()
    state = jax.jit(jax.vmap(algo.init_state))(keys)
    train = jax.jit(jax.vmap(lambda ts: algo.train(train_state=ts)), donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - start
    result = dict(base, compile_s=compile_s, run_s=0.0, steps=[], returns=[[] for _ in range(args.seeds)],
                  complete=False)
    resume = getattr(args, "resume", False) and state_dir is not None
    if resume and checkpointing.latest_step(state_dir) is not None:
        saved, meta = checkpointing.load(state_dir, jax.eval_shape(lambda: _Checkpointed(state.global_step[0], state)))
        saved = saved.state
        if meta["result"]["settings"] != result["settings"]:
            raise checkpointing.CheckpointError(
                f"{str(state_dir)!r} holds a run of other settings; resume it with the settings it was started "
                "with, or remove the folder to start again")
        state = jax.device_put(saved, jax.tree.map(lambda x: x.sharding, state))
        record = dict(at_env_steps=meta["result"]["steps"][-1], versions=result["versions"], compile_s=compile_s)
        result = meta["result"] | {"resumes": meta["result"].get("resumes", []) + [record]}
        print(f"{task:>12} td3-rejax: resumed at {record['at_env_steps']} steps", flush=True)
    elif state_dir is not None and state_dir.exists():  # a fresh start: no stale state to mix in
        shutil.rmtree(state_dir)
    store = (checkpointing.Checkpointer(state_dir, keep=1)
             if state_dir is not None and (getattr(args, "checkpoint", False) or resume) else None)
    done_before = len(result["steps"])
    for i in range(done_before, num_chunks):
        if getattr(args, "max_chunks", 0) and i - done_before >= args.max_chunks:
            break
        chunk_start = time.perf_counter()
        state, returns = jax.block_until_ready(train(state))
        result["run_s"] += time.perf_counter() - chunk_start
        result["steps"].append(int(np.asarray(state.global_step)[0]))
        for seed, value in enumerate(np.asarray(returns)[:, -1].tolist()):
            result["returns"][seed].append(value)
        result["complete"] = i + 1 == num_chunks
        save(result)
        if store is not None and not result["complete"]:
            store.save(_Checkpointed(state.global_step[0], state), {"result": result})
        print(f"{task:>12} td3-rejax: {result['steps'][-1]:>8} steps  return {np.mean(returns):8.1f}  "
              f"{result['run_s']:6.0f} s", flush=True)
    if store is not None:
        store.close()
    if result["complete"] and state_dir is not None and state_dir.exists():
        shutil.rmtree(state_dir)
    return result


def run_sac_brax(task: str, args, save=lambda result: None, state_dir: Path | None = None,
                 run_file: Path | None = None) -> dict:
    """brax's SAC on ``task``, one seed after another (``sac.train`` is not vmappable), each seed's
    evaluation curve collected by ``progress_fn`` (brax's first evaluation, before training, is
    left out; the others come every ``eval_every`` steps after brax's prefill, ending at
    ``total_steps``). The run file is saved after each seed; ``returns`` holds the finished seeds.
    With ``--resume`` the finished seeds in ``run_file`` (a run of the same settings) are kept and the next ones run
    (``--max-chunks`` N: at most N seeds this call). ``run_s`` sums each seed's whole
    ``sac.train`` call, its compiles included (brax compiles inside ``train``)."""
    del state_dir  # a seed is the unit that is saved: nothing to checkpoint within one
    settings = settings_for(task, "sac-brax", args)
    check(settings, "sac-brax")
    base = dict(task=task, algo="sac-brax", settings=settings, versions=versions(), note=NOTES["sac-brax"],
                num_chunks=args.seeds)
    try:
        from brax.training.agents.sac import networks as sac_networks
        from brax.training.agents.sac import train as sac
    except ImportError as error:
        return _not_run(base, error, save)
    brax_compat.install()  # brax 0.14.2's SAC calls jax.device_put_replicated, gone since jax 0.10
    import functools

    info = make_env(task, backend=settings["backend"], episode_length=settings["episode_length"])
    evals = settings["total_steps"] // settings["eval_every"]
    result = dict(base, compile_s=0.0, run_s=0.0, seed_s=[], steps=[], returns=[], complete=False)
    if getattr(args, "resume", False) and run_file is not None and run_file.is_file():
        saved = json.loads(run_file.read_text())
        if saved.get("returns") and saved.get("settings") != settings:
            raise checkpointing.CheckpointError(
                f"{str(run_file)!r} holds seeds of other settings; resume it with the settings it was started "
                "with, or remove the file to start again")
        if saved.get("returns"):
            result = saved | {"resumes": saved.get("resumes", []) + [dict(at_seed=len(saved["returns"]),
                                                                         versions=result["versions"])]}
            print(f"{task:>12} sac-brax: resumed at seed {len(saved['returns'])}", flush=True)
    factory = functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=tuple(settings["hidden"]))
    first = len(result["returns"])
    for seed in range(first, args.seeds):
        if getattr(args, "max_chunks", 0) and seed - first >= args.max_chunks:
            break
        curve = []

        def progress(step, metrics, curve=curve):
            if step > 0:  # brax evaluates once before training; the script's grid starts after
                curve.append((int(step), float(metrics["eval/episode_reward"])))

        seed_start = time.perf_counter()
        sac.train(info.raw, num_timesteps=settings["total_steps"], episode_length=info.episode_length,
                  action_repeat=settings["action_repeat"], num_envs=settings["num_envs"],
                  num_eval_envs=settings["eval_episodes"], learning_rate=settings["learning_rate"],
                  discounting=settings["discounting"], seed=seed, batch_size=settings["batch_size"],
                  num_evals=evals + 1, normalize_observations=settings["normalize_observations"],
                  reward_scaling=settings["reward_scaling"], tau=settings["tau"],
                  min_replay_size=settings["min_replay_size"], max_replay_size=settings["max_replay_size"],
                  grad_updates_per_step=settings["num_envs"], deterministic_eval=settings["deterministic_eval"],
                  network_factory=factory, progress_fn=progress)
        seconds = time.perf_counter() - seed_start
        result["seed_s"].append(seconds)
        result["run_s"] += seconds
        result["steps"] = [step for step, _ in curve]
        result["returns"].append([value for _, value in curve])
        result["complete"] = len(result["returns"]) == args.seeds
        save(result)
        print(f"{task:>12} sac-brax: seed {seed} final return {curve[-1][1]:8.1f}  {seconds:6.0f} s", flush=True)
    return result


def _not_run(base: dict, error: Exception, save) -> dict:
    reason = f"{type(error).__name__}: {error}".splitlines()[0]
    print(f"{base['task']:>12} {base['algo']}: not run ({reason})", file=sys.stderr, flush=True)
    result = dict(base, compile_s=0.0, run_s=0.0, steps=[], returns=[], complete=False, not_run=reason)
    save(result)
    return result


RUNNERS = {"td3-rejax": run_rejax_td3, "sac-brax": run_sac_brax}


def run(task: str, algo: str, args, save=lambda result: None, state_dir: Path | None = None,
        run_file: Path | None = None) -> dict:
    """One peer's run of ``task`` (``RUNNERS``), returning ``locomotion.run``'s result dict."""
    return RUNNERS[algo](task, args, save=save, state_dir=state_dir, run_file=run_file)
