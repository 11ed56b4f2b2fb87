"""What a method is: a frozen description plus a few pure hook functions.

The learner (``coopac.learner``) owns the update order; a method only says what makes its paper
different: how many actors and critics it has, its critic target (per pair), its critic loss, an actor-loss
weight, its action-selection rule, its schedule, and optional auxiliary networks (N-Step's V_N).

Hooks receive a :class:`Ctx` that holds the minibatch and the current parameters. All of them are traced
inside one ``jax.jit``; ``p`` (the pair) may be a traced integer.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp

from coopac import nets


@dataclass
class Ctx:
    """Inputs of the method hooks for one minibatch.

        ``batch`` holds ``obs [B, o]``, ``action [B, m]``, ``reward [B]``, ``next_obs [B, o]`` and
        ``discount [B]`` = gamma * (1 - terminated) (truncation is not termination, so it bootstraps).
        ``actor``/``critic`` are the current stacked parameters, ``actor_target``/``critic_target`` the target
        copies (``actor_target`` is ``None`` for methods without target actors), ``aux`` the online parameters of
    the auxiliary networks by name (``coopac.value_net``; ``aux["vn"]``: N-Step's V_N). ``consts`` are the resolved
        method constants (Python numbers), ``cfg`` the run's :class:`coopac.config.Config`, ``it`` the number of
        training iterations done before this one (traced).
    """

    batch: dict
    actor: Any
    actor_target: Any
    critic: Any
    critic_target: Any
    aux: dict
    consts: dict
    cfg: Any
    it: jax.Array

    def replace(self, **changes) -> Ctx:
        return dataclasses.replace(self, **changes)

    # -- building blocks shared by the target rules -------------------------------------------------
    @property
    def n_actors(self) -> int:
        return jax.tree.leaves(self.actor)[0].shape[0]

    def policy(self, p, obs):
        """mu_p(s), the current online actor p."""
        return nets.actor_apply(nets.index(self.actor, p), obs)

    def online_q(self, obs, action):
        """Every current critic on (s, a): [C, B]."""
        return nets.critics_apply(self.critic, obs, action)

    def target_policy(self, p, obs):
        """mu'_p(s): target actor p, or the online actor for methods without target actors (CAL)."""
        params = self.actor if self.actor_target is None else self.actor_target
        return nets.actor_apply(nets.index(params, p), obs)

    def smoothing_noise(self, key, shape):
        """Target-policy smoothing: clip(N(0, sigma^2), -c, c) in the normalised action box (A_max = 1)."""
        noise = self.cfg.target_noise * jax.random.normal(key, shape)
        return jnp.clip(noise, -self.cfg.noise_clip, self.cfg.noise_clip)

    def smoothed_next_action(self, p, key, samples: int | None = None):
        """clip(mu'_p(s') + eps): [B, m], or [K, B, m] with ``samples=K`` independent noises."""
        a = self.target_policy(p, self.batch["next_obs"])
        shape = a.shape if samples is None else (samples, *a.shape)
        return jnp.clip(a + self.smoothing_noise(key, shape), -1.0, 1.0)

    def target_q(self, actions, obs=None):
        """All target critics on ``actions`` at next states (or ``obs``): [C, ...batch]."""
        obs = self.batch["next_obs"] if obs is None else obs
        if actions.ndim == 3:  # [K, B, m]: broadcast the states over the samples
            obs = jnp.broadcast_to(obs, (actions.shape[0], *obs.shape))
        return nets.critics_apply(self.critic_target, obs, actions)

    def bootstrap(self, next_value):
        """r + gamma (1 - d) * next_value."""
        return self.batch["reward"] + self.batch["discount"] * next_value


def mse_critic_loss(ctx: Ctx, p, pred, y):
    """Sum over the pair's critics of the mean squared TD error. ``pred`` is [k, B]; k critics belong to p."""
    return jnp.sum(jnp.mean((pred - y[None]) ** 2, axis=-1))


def unit_actor_weight(ctx: Ctx, p):
    return 1.0


@dataclass(frozen=True)
class Method:
    """A base method of the paper's Table 1 and its hooks.

    Layout: ``actors`` x ``critics`` when the method runs alone; ``wrapped_pairs`` actor-critic pairs when the
    framework wraps it (spec 4.1: one actor per critic). Schedule: ``simultaneous`` methods (CAL) step all
    critics, then all actors, at once; the others update pair by pair (spec 4.3), on a fresh minibatch per
    pair where ``fresh_batch_per_pair``. ``selection`` is ``"own"`` (argmax_i Q_i(s, mu_i(s)), ties to the
    lowest index) or ``"critic_sum"`` (CAL: argmax_i sum_j Q_j(s, mu_i(s)), ties to the highest index).
    ``reads_budget``: a hook reads ``cfg.steps`` (SW's schedule), so a run's budget cannot be extended.
    """

    name: str
    title: str
    actors: int
    critics: int
    wrapped_pairs: int
    target: Callable  # (ctx, p, key) -> y [B]
    actor_delay: int = 2
    fresh_batch_per_pair: bool = False
    simultaneous: bool = False
    target_actors: bool = True
    selection: str = "own"
    critic_loss: Callable = mse_critic_loss  # (ctx, p, pred [k, B], y [B]) -> scalar
    actor_weight: Callable = unit_actor_weight  # (ctx, p) -> scalar weight of the base actor loss
    aux: tuple = ()  # its auxiliary networks (``coopac.value_net.AuxNet``: N-Step's V_N)
    episode_rewards: Callable | None = None  # (rewards [T], consts) -> rewards [T]: host side, at episode end
    configure: Callable | None = None  # (method, consts) -> method: layout that depends on a constant
    reads_budget: bool = False
    confidence: str = "high"
    source: str = ""
    notes: str = ""
    options: dict = field(default_factory=dict)  # constant name -> one-line help
    choices: dict = field(default_factory=dict)  # constant name -> its allowed values (checked up front)
    constants: dict = field(default_factory=dict)  # constant name -> default (--method-arg NAME=VALUE)
    per_env: dict = field(default_factory=dict)  # environment family -> {constant: value} over the defaults
    ranges: dict = field(default_factory=dict)  # constant name -> (low, high), either None: inclusive bounds

    def resolved(self, consts: dict) -> Method:
        return self if self.configure is None else self.configure(self, consts)


def with_critics(method: Method, count) -> Method:
    """The method with ``count`` critics alone and ``count`` pairs when wrapped (one actor per critic)."""
    n = int(count)
    if n < 2:
        raise ValueError(f"{method.name}: num_critics must be >= 2, got {n}")
    return dataclasses.replace(method, critics=n, wrapped_pairs=n)


def min_over_critics_target(ctx: Ctx, p, key):
    """TD3's clipped double-Q target at pair p's own smoothed action: r + gamma (1-d) min_j Q'_j(s', a~_p).

    With one actor this is TD3; wrapped, every pair bootstraps from its own target actor and the minimum
    over *all* target critics (spec A15).
    """
    q = ctx.target_q(ctx.smoothed_next_action(p, key))
    return ctx.bootstrap(q.min(axis=0))


def weighted_mean_over_samples(q: jax.Array, weights: jax.Array, eps: float = 1e-12) -> jax.Array:
    """sum_k w_k q_k / sum_k w_k over axis 0, safe when every weight is 0 (falls back to the plain mean)."""
    weights = weights + eps
    return jnp.sum(weights * q, axis=0) / jnp.sum(weights, axis=0)


def all_smoothed_next_actions(ctx: Ctx, key) -> jax.Array:
    """Every target actor's smoothed next action with *one* shared noise draw (DARC): [n, B, m]."""
    a = jax.vmap(lambda p: ctx.target_policy(p, ctx.batch["next_obs"]))(jnp.arange(ctx.n_actors))
    return jnp.clip(a + ctx.smoothing_noise(key, a.shape[1:])[None], -1.0, 1.0)


def sampled_min_q(ctx: Ctx, p, key, samples: int):
    """K smoothed target actions of pair p per transition and min_j Q'_j at each: q [K, B], and the
    unclipped noise [K, B, m] (for SD3's optional importance weights). One batched critic call."""
    a = ctx.target_policy(p, ctx.batch["next_obs"])
    raw = ctx.cfg.target_noise * jax.random.normal(key, (samples, *a.shape))
    noise = jnp.clip(raw, -ctx.cfg.noise_clip, ctx.cfg.noise_clip)
    actions = jnp.clip(a[None] + noise, -1.0, 1.0)
    return ctx.target_q(actions).min(axis=0), raw


def softmax_operator(q: jax.Array, beta: float, log_prior: jax.Array | None = None) -> jax.Array:
    """SD3's softmax over samples (axis 0): sum_k w_k q_k / sum_k w_k, w_k = exp(beta (q_k - max q)).

    Shifting by the max keeps every exponent <= 0, so it cannot overflow; ``log_prior`` (added to the log
    weights) carries optional importance weights."""
    logits = beta * (q - q.max(axis=0, keepdims=True))
    if log_prior is not None:
        logits = logits + log_prior
        logits = logits - logits.max(axis=0, keepdims=True)
    return weighted_mean_over_samples(q, jnp.exp(logits))
