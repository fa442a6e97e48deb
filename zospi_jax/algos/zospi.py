"""ZOSPI (Sun et al. 2020, Algorithm 1): regress pi(s) onto a+, the best of sampled actions
scored by the critic (Eq. 2).

Twin critics with TD3's clipped target smoothing; the actor steps on every update (the authors'
code) and the targets every 2 updates (``actor_every`` and ``target_every``: TD3 steps its actor
every 2 updates, so ``actor_every=2`` matches its actor steps too). The switches ``zo_critic``, ``zo_center``,
``zo_mask``, ``global_range``, ``clip_candidates`` and ``zo_search`` (the paper's Algorithm 3
with ``refine``) choose how a+ is found and which states count; ``zospi_jax.core.sampling`` holds
the search itself. ``make_zeroth_order_actor_loss`` is shared with ZOSPI-UCB, which ranks the
candidates by an upper bound instead.

The authors' perturbation network (``--algo-kwargs perturb_phi=0.05``, the ``authors`` preset;
docs/authors_variant.md): a residual xi(s, a) = clip(a + phi * half-range * tanh(MLP([s, a])), box),
its MLP 400x300 as the authors' (``perturb_hidden``), trained by gradient ascent on Q_1(s, xi(s, a)) over global samples. The agent acts and is
evaluated with xi(s, pi(s)); every candidate but the centre passes through the TARGET xi before it
is scored, and a+ is the perturbed winner that pi(s) is regressed onto; the critic target's next
action is pi'(s') without it. So the published ZOSPI is a hybrid of the zeroth-order step and a
policy gradient through xi. phi = 0 (the default) is the plain ZOSPI above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from zospi_jax.algos.base import (SMOOTHING_TRACED, ActorLoss, LearnerView, Networks, RunConfig, Schedule,
                                  TargetSmoothing, check_update_schedule, deterministic_actor,
                                  make_policy_next_value, next_post_init)
from zospi_jax.algos.registry import Algorithm, register_algorithm
from zospi_jax.core.networks import MLP, as_box, score_candidates
from zospi_jax.core.sampling import global_samples, zeroth_order_search

PERTURB_HIDDEN = "400x300"
"""The perturbation network's hidden layers, as the authors' PHI_NET (ReLU)."""


@dataclass(frozen=True)
class CandidateSettings:
    """Where the candidates come from: pi(s), ``n_local`` samples around it and ``n_global`` over
    the box. ``sampling.sample_candidates`` reads every one of them (``candidate_kwargs``), so an
    algorithm that samples candidates of its own extends this class and takes no setting it
    ignores. ``local_std`` is traced; the others are static."""

    n_local: int = 50
    """Candidate actions sampled around pi(s)."""
    n_global: int = 50
    """Candidate actions sampled uniformly over the action box."""
    local_dist: Literal["gaussian", "uniform"] = "gaussian"
    """Local sampling: gaussian with std local_std (paper) or uniform of half-width local_std
    (authors' code)."""
    local_std: float = 0.3
    """Scale of the local samples, as a fraction of the action half-range (traced)."""
    global_range: float = 1.0
    """Half-width of the box the global samples are drawn from, as a multiple of the action
    half-range, around the box's centre. 1.0: the action box itself."""
    global_range_per_action_dim: bool = False
    """Multiply global_range by the action dimension. The authors' code draws (U - 0.5) *
    action_dim * max_action, i.e. global_range 0.5 with this on: a box that grows with the
    action dimension (which looks like a bug; the paper says uniform over the action space)."""
    clip_candidates: bool = True
    """Clip the global samples (and refined points) into the action box. The current action and
    the local samples are always clipped; the authors' code leaves the global samples unclipped."""

    def __post_init__(self):
        for name in ("n_local", "n_global"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.n_local + self.n_global == 0:
            raise ValueError("n_local + n_global must be >= 1 (zero candidates to search)")
        for name in ("local_std", "global_range"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {getattr(self, name)}")
        next_post_init(super())

    @property
    def num_candidates(self) -> int:
        """pi(s), the local and the global samples."""
        return 1 + self.n_local + self.n_global

    def global_half_width(self, action_size: int) -> float:
        """The global box's half-width as a multiple of the action half-range."""
        return self.global_range * (action_size if self.global_range_per_action_dim else 1)

    def candidate_kwargs(self, action_size: int) -> dict:
        """The static keywords of ``sampling.sample_candidates`` (and ``zeroth_order_search``) these
        settings give; the call adds the key, pi(s), the traced ``local_std`` and the box."""
        return dict(n_local=self.n_local, n_global=self.n_global, local_dist=self.local_dist,
                    global_range=self.global_half_width(action_size), clip_global=self.clip_candidates)


@dataclass(frozen=True)
class ZerothOrderSettings(CandidateSettings):
    """The zeroth-order step's settings, shared by ZOSPI and ZOSPI-UCB
    (``make_zeroth_order_actor_loss`` reads every one): the candidates', which critic scores
    them and around which actor, the improvement mask, the paper's Algorithm 3, and the scoring
    pass's number format. Set as ``--algo-kwargs name=value``, by name on the command line and
    in files (``--n-global 10``, a YAML key), or in Python as ``Config(algo_kwargs={"n_global": 10})``."""

    zo_critic: Literal["online", "target"] = "online"
    """Which critic parameters score the candidates: online (the critic just updated) or target
    (its Polyak average; the authors' code scores with the target critic's Q1)."""
    zo_center: Literal["online", "target"] = "online"
    """Which actor's action is candidate 0 and the centre of the local samples: online pi(s),
    or target pi'(s) (the authors' code). The online actor is regressed onto a+ either way."""
    zo_mask: bool = False
    """Regress only on the states where Q(s, a+) > Q(s, centre action) under the scoring critic
    (the authors' code); the loss is averaged over those states, and is 0 when there is none.
    Off: every state of the batch."""
    zo_search: Literal["sample", "refine"] = "sample"
    """How a+ is searched: sample (Algorithm 1: one argmax over the candidates) or refine (the
    paper's Algorithm 3, consistent iteration: each global sample is first moved by refine_steps
    steps of local search; a+ is the best of pi(s), the local samples and the refined points).
    refine scores n_global * n_refine extra candidates per step and state."""
    refine_steps: int = 3
    """m, the local-search steps of each global sample (zo_search=refine)."""
    n_refine: int = 8
    """Gaussian samples drawn around each point per refinement step (zo_search=refine)."""
    refine_scale: float = 0.1
    """mu, the std of the refinement samples, as a fraction of the action half-range
    (zo_search=refine)."""
    refine_step: float = 1.0
    """h in (0, 1], the fraction of the way to the best refinement sample taken per step
    (zo_search=refine)."""
    score_dtype: Literal["float32", "bfloat16"] = "float32"
    """Number format of the candidate scoring pass. bfloat16 runs the critic's hidden layers on
    the batch x candidates rows in bfloat16 (half the memory traffic of that pass on a GPU) and
    keeps its output layer in float32; only the choice of a+ sees it: a+ itself, the actor's
    loss and every critic update stay float32."""

    def __post_init__(self):
        super().__post_init__()
        if self.zo_search == "refine" and self.n_global == 0:
            raise ValueError("n_global must be >= 1 for zo_search=refine (no global samples to refine)")
        if not (math.isfinite(self.refine_scale) and self.refine_scale > 0.0):
            raise ValueError(f"refine_scale must be a positive finite number, got {self.refine_scale}")
        if not 0.0 < self.refine_step <= 1.0:
            raise ValueError(f"refine_step must be in (0, 1], got {self.refine_step}")
        for name in ("refine_steps", "n_refine"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")


@dataclass(frozen=True)
class ZospiSettings(TargetSmoothing, ZerothOrderSettings):
    """ZOSPI's own settings: the search's, how the candidates are ranked, TD3's target smoothing
    (traced), and the authors' perturbation network."""

    zo_score: Literal["first", "min", "mean"] = "first"
    """Which critic value ranks the candidates: the first critic, min or mean over critics."""
    perturb_phi: float = 0.0
    """Bound of the authors' perturbation network as a fraction of the action half-range (their
    drivers: 0.05); 0 turns it off. It steps with the actor's optimiser and ``actor_lr`` (the
    authors use 3e-4 for both) and its target with the actor's target."""
    perturb_samples: int = 50
    """Global samples per state in the perturbation network's loss (the authors' 50)."""
    perturb_hidden: str = PERTURB_HIDDEN
    """The perturbation network's hidden widths joined by ``x`` (the authors' ``400x300``; a run
    with smaller actor and critic may match them, e.g. ``64x64``)."""
    actor_every: int = 1
    """The actor steps on every ``actor_every``-th critic update (the authors' code: every
    update; TD3: every 2)."""
    target_every: int = 2
    """The target networks are Polyak-averaged on every ``target_every``-th critic update (the
    authors' ``policy_freq`` of 2)."""

    @property
    def perturb_layers(self) -> tuple[int, ...]:
        return tuple(int(w) for w in str(self.perturb_hidden).split("x"))

    def __post_init__(self):
        super().__post_init__()  # the search's checks and the target smoothing's
        check_update_schedule(self)
        widths = str(self.perturb_hidden).split("x")
        if not all(w.isdigit() and int(w) > 0 for w in widths):
            raise ValueError(f"setting perturb_hidden must be positive widths joined by x (like 400x300), "
                             f"got {self.perturb_hidden!r}")
        if not (math.isfinite(self.perturb_phi) and 0.0 <= self.perturb_phi <= 1.0):
            raise ValueError(f"setting perturb_phi must be in [0, 1], got {self.perturb_phi}")
        if self.perturb_samples < 1:
            raise ValueError(f"setting perturb_samples must be >= 1, got {self.perturb_samples}")


class PerturbedActor(nn.Module):
    """pi(s) (``MLP_0``, the deterministic actor) followed by the perturbation network xi
    (``perturb``); ``__call__`` is the action the agent takes, xi(s, pi(s))."""

    hidden: Sequence[int]
    action_size: int
    action_low: float | tuple[float, ...] = -1.0
    action_high: float | tuple[float, ...] = 1.0
    phi: float = 0.05
    perturb_hidden: Sequence[int] = (400, 300)

    def setup(self):
        self.mlp = MLP(self.hidden, self.action_size, name="MLP_0")
        self.residual = MLP(tuple(self.perturb_hidden), self.action_size, name="perturb")

    def base(self, obs):
        """pi(s) alone: tanh scaled into the box, as ``networks.Actor``."""
        low, high = as_box(self.action_low), as_box(self.action_high)
        return low + (high - low) / 2.0 * (jnp.tanh(self.mlp(obs)) + 1.0)

    def perturb(self, obs, actions):
        """xi(s, a) for obs [..., O] and actions [..., A] of the same leading shape."""
        low, high = as_box(self.action_low), as_box(self.action_high)
        delta = jnp.tanh(self.residual(jnp.concatenate([obs, actions], axis=-1)))
        return jnp.clip(actions + self.phi * (high - low) / 2.0 * delta, low, high)

    def __call__(self, obs):
        return self.perturb(obs, self.base(obs))


def make_actor(config: RunConfig, action_size: int, action_low, action_high):
    phi = config.algo_settings.perturb_phi
    if phi == 0.0:
        return deterministic_actor(config, action_size, action_low, action_high)
    return PerturbedActor(tuple(config.actor_hidden), action_size, action_low, action_high, phi,
                          config.algo_settings.perturb_layers)


def _perturbed(nets: Networks) -> bool:
    return isinstance(nets.actor, PerturbedActor)


def _base(nets: Networks, params, obs):
    """pi(s) without the perturbation network (the whole actor when there is none)."""
    if _perturbed(nets):
        return nets.actor.apply(params, obs, method=PerturbedActor.base)
    return nets.actor.apply(params, obs)


def _perturb(nets: Networks, params, obs, actions):
    """xi(s, a) for obs [B, O] and actions [B, N, A]."""
    obs = jnp.broadcast_to(obs[:, None, :], actions.shape[:2] + obs.shape[-1:])
    return nets.actor.apply(params, obs, actions, method=PerturbedActor.perturb)


def reduce_scores(q: jax.Array, how: str) -> jax.Array:
    """Critic values [K, N] -> one score per candidate [N]."""
    if how == "first":
        return q[0]
    if how == "min":
        return jnp.min(q, axis=0)
    if how == "mean":
        return jnp.mean(q, axis=0)
    raise ValueError(f"unknown zo_score {how!r}")


ZEROTH_ORDER_DIAGNOSTICS = ("zo_improved", "zo_from_centre", "zo_from_local", "zo_from_global", "zo_from_refined",
                            "zo_gain", "zo_distance", "zo_regression_error")
"""What the zeroth-order step did, per actor step (means over the batch's states): the share of
states where a+ scores above the centre action; the shares of winners that are the centre, a local
sample, a global sample, a refined point (``zo_search=refine``); the score gain of a+ over the
centre; the distance |a+ - pi(s)|; the regression error |pi(s) - a+|^2 summed over dimensions."""


def search_diagnostics(found, current: jax.Array, config: RunConfig) -> dict[str, jax.Array]:
    """``ZEROTH_ORDER_DIAGNOSTICS`` of one search (``sampling.SearchResult``) from pi(s) ``current``."""
    settings = config.algo_settings
    first_global = 1 + settings.n_local
    globals_ = (found.index >= first_global).astype(jnp.float32)
    refined = settings.zo_search == "refine"
    difference = current - found.action
    return {
        "zo_improved": jnp.mean((found.score > found.centre_score).astype(jnp.float32)),
        "zo_from_centre": jnp.mean((found.index == 0).astype(jnp.float32)),
        "zo_from_local": jnp.mean(((found.index > 0) & (found.index < first_global)).astype(jnp.float32)),
        "zo_from_global": jnp.zeros(()) if refined else jnp.mean(globals_),
        "zo_from_refined": jnp.mean(globals_) if refined else jnp.zeros(()),
        "zo_gain": jnp.mean(found.score - found.centre_score),
        "zo_distance": jnp.mean(jnp.linalg.norm(difference, axis=-1)),
        "zo_regression_error": jnp.mean(jnp.sum(difference ** 2, axis=-1)),
    }


def make_zeroth_order_actor_loss(nets: Networks, config: RunConfig, reduce: Callable[[jax.Array, object], jax.Array],
                                 first_member_only: bool = False,
                                 at_best: Callable[[jax.Array, object], dict] | None = None) -> ActorLoss:
    """The L2 regression of pi(s) onto a+ (Eq. 2), where a+ maximises ``reduce(Q [K, ...], hp)``
    over the candidates. ``first_member_only``: score with the first critic alone (the rest
    are not evaluated: scoring is the hot spot, batch x candidates rows). The ``aux`` dict holds
    ``search_diagnostics`` and, with ``at_best``, ``at_best(Q [K, B] at a+, hp)``'s entries."""

    perturbed = _perturbed(nets)
    settings = config.algo_settings

    def zospi_actor_loss(actor_params, view: LearnerView, obs, key, hp):
        current = _base(nets, actor_params, obs)
        centre = _base(nets, view.actor_target, obs) if settings.zo_center == "target" else current
        critic_params = view.critic_target if settings.zo_critic == "target" else view.critic
        scoring_params = jax.tree.map(lambda p: p[:1], critic_params) if first_member_only else critic_params

        def score(o, candidates):
            return reduce(score_candidates(settings.score_dtype, scoring_params, o, candidates), hp)

        refine = dict(steps=settings.refine_steps, n_samples=settings.n_refine, scale=settings.refine_scale,
                      step_size=settings.refine_step)
        found = zeroth_order_search(
            key, obs, jax.lax.stop_gradient(centre), score,
            search=settings.zo_search, refine=refine, local_std=hp.algo["local_std"],
            action_low=nets.action_low, action_high=nets.action_high,
            **settings.candidate_kwargs(nets.actor.action_size),
            transform=(lambda o, c: _perturb(nets, view.actor_target, o, c)) if perturbed else None,
        )
        errors = jnp.sum((current - found.action) ** 2, axis=-1)
        if settings.zo_mask:
            improved = (found.score > found.centre_score).astype(errors.dtype)
            loss = jnp.sum(improved * errors) / jnp.maximum(jnp.sum(improved), 1.0)
        else:
            loss = jnp.mean(errors)
        aux = {"q": jnp.mean(found.score), **search_diagnostics(found, jax.lax.stop_gradient(current), config)}
        if at_best is not None:
            q_best = score_candidates(settings.score_dtype, critic_params, obs, found.action[:, None])[..., 0]
            aux.update(at_best(q_best, hp))
        if perturbed:
            perturb_loss = perturbation_loss(nets, config, actor_params, view, obs, jax.random.fold_in(key, 1))
            aux["perturb_loss"] = perturb_loss
            loss = loss + perturb_loss
        return loss, aux

    return zospi_actor_loss


def perturbation_loss(nets: Networks, config: RunConfig, actor_params, view: LearnerView, obs, key) -> jax.Array:
    """-mean Q_1(s, xi(s, a)) over ``perturb_samples`` global samples a per state (the authors'
    perturb_loss: the online critic's first member, the online xi). Its gradient reaches only
    xi's parameters: the samples do not depend on pi."""
    settings = config.algo_settings
    samples = global_samples(key, obs.shape[0] * settings.perturb_samples, nets.actor.action_size,
                             nets.action_low, nets.action_high, settings.global_half_width(nets.actor.action_size))
    samples = samples.reshape(obs.shape[0], settings.perturb_samples, -1)
    if settings.clip_candidates:
        samples = jnp.clip(samples, nets.action_low, nets.action_high)
    first = jax.tree.map(lambda p: p[:1], view.critic)
    return -jnp.mean(score_candidates(jnp.float32, first, obs, _perturb(nets, actor_params, obs, samples)))


def make_next_value(nets: Networks, config: RunConfig):
    """min_k Q'_k(s', pi'(s') + clipped noise), pi' without the perturbation network (as the authors)."""
    return make_policy_next_value(nets, smoothing=True, act=lambda params, obs: _base(nets, params, obs))


def scored_candidates(config: RunConfig) -> int:
    """Candidates each critic scores per state: pi(s), the local and the global samples (and,
    with ``refine``, the refinement samples of every global one)."""
    s = config.algo_settings
    refined = s.n_global * s.n_refine * s.refine_steps if s.zo_search == "refine" else 0
    return s.num_candidates + refined


def scored_actions(config: RunConfig) -> int:
    """``scored_candidates``, and the perturbation network's samples when it is on."""
    settings = config.algo_settings
    return scored_candidates(config) + (settings.perturb_samples if settings.perturb_phi > 0 else 0)


def make_actor_loss(nets: Networks, config: RunConfig) -> ActorLoss:
    how = config.algo_settings.zo_score
    return make_zeroth_order_actor_loss(nets, config, lambda q, hp: reduce_scores(q, how),
                                        first_member_only=how == "first")


ZOSPI = register_algorithm(Algorithm(
    name="zospi",
    summary="zeroth-order regression of pi(s) onto the best sampled action (Algorithm 1)",
    schedule=lambda config: Schedule(num_critics=2, actor_every=config.algo_settings.actor_every,
                                     target_every=config.algo_settings.target_every),
    make_actor_loss=make_actor_loss,
    make_next_value=make_next_value,
    make_actor=make_actor,
    settings=ZospiSettings,
    older_settings={"policy_delay": ("target_every",)},
    traced=("local_std",) + SMOOTHING_TRACED,
    diagnostics=ZEROTH_ORDER_DIAGNOSTICS,
    scored_actions=scored_actions,
))
