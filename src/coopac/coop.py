"""The paper's contribution: the competition (``select_pair``: which pair acts) and the collaborative loss
(``coop_loss``, seed Eqs. 7-9, spec section 3), whose variants (``--coop``) are registered ``Variant`` objects:
``none``, ``I``, ``II`` and the Table 2 ablations ``actor`` and ``critic`` here, a plugin's with ``register``.

Everything here is a pure function of one actor's live action and the detached actions and values of all
pairs, so it can be added to the actor loss of *any* method::

    from coopac.coop import coop_loss
    actions = actors_apply(actor_params, obs)                 # [n, B, m]
    self_q = critics_apply_paired(critic_params, obs, actions) # [n, B], q_k = Q_k(s, a_k)
    a_i = actor_apply(actor_params_i, obs)                     # live: gradients flow into actor i only
    loss_i = base_actor_loss_i + coop_loss("I", i, a_i, actions, self_q)

Shapes: ``n`` pairs, batch ``B``, action dim ``m``. Inputs that must carry no gradient (the other actors'
actions, every Q-value inside a gate, V) are wrapped in ``stop_gradient`` here, so callers cannot leak one.

Implementation II and its value net. Eq. 8 imitates a_k when A_ik > A_ii, with A_ik = Q_i(s, a_k) - V(s) and
A_ii = Q_i(s, a_i) - V(s): the same V(s) on both sides, so the comparison is Q_i(s, a_k) > Q_i(s, a_i) and V
has no influence on any action, loss or gradient (spec 3.3, A12). ``coop_loss`` therefore evaluates the
indicator on the Q-values alone. The learner's ``--value-net`` chooses what else happens: ``skip`` (default)
builds no V at all; ``train`` trains V on Eq. 10 every iteration (one step on one minibatch), as the paper
does, and logs its loss, but never reads it, so both modes compute the same actors, critics and targets (a
test checks it bit for bit).
Passing ``value`` here evaluates the paper's literal A_ik > A_ii instead; it differs from the V-free form
only where float rounding of the two subtractions flips a near-tie.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from coopac import nets

REDUCTIONS = ("sum", "mean")
sg = jax.lax.stop_gradient


def select_pair(critic, obs: jax.Array, actions: jax.Array, selection: str) -> jax.Array:
    """The competition (spec 3.5): which of the n pairs acts in each state, ``pick [N]``, for the actors'
    ``actions [n, N, m]``. ``"own"``: argmax_i Q_i(s, a_i), ties to the lowest index; ``"critic_sum"`` (CAL):
    argmax_i sum_j Q_j(s, a_i), ties to the last actor. One actor always acts."""
    n = actions.shape[0]
    if n == 1:
        return jnp.zeros(obs.shape[0], jnp.int32)
    if selection == "critic_sum":
        score = jax.vmap(lambda ai: nets.critics_apply(critic, obs, ai).sum(axis=0))(actions)
        return (n - 1 - jnp.argmax(score[::-1], axis=0)).astype(jnp.int32)
    score = nets.critics_apply_paired(nets.index(critic, jnp.arange(n)), obs, actions)
    return jnp.argmax(score, axis=0).astype(jnp.int32)


def compete(critic, obs: jax.Array, actions: jax.Array, selection: str) -> tuple[jax.Array, jax.Array]:
    """The acting action of every state, ``action [N, m]``, and its pair, ``pick [N]`` (``select_pair``), of
    the actors' proposals ``actions [n, N, m]``: what training, evaluation and ``load_policy`` all act by."""
    pick = select_pair(critic, obs, actions, selection)
    return jnp.take_along_axis(actions, pick[None, :, None], axis=0)[0], pick


def heaviside_half(x: jax.Array) -> jax.Array:
    """Fs(x) = (sgn(x) + 1) / 2: 1 for x > 0, 0 for x < 0, 1/2 at an exact tie (spec A5)."""
    return 0.5 * (jnp.sign(x) + 1.0)


def _sum_over_others(i, per_k: jax.Array) -> jax.Array:
    """sum_{k != i} of a per-partner batch mean: per_k is [n, B]."""
    others = jnp.arange(per_k.shape[0]) != i
    return jnp.sum(jnp.where(others, per_k.mean(axis=1), 0.0))


class Terms(NamedTuple):
    """What a variant's loss reads, for actor ``i`` against every pair k (all [n, B]; ``None`` where the
    variant does not need it). Everything but ``q_live`` is detached."""

    i: jax.Array | int
    gap: jax.Array  # ||sg[a_k] - a_i||^2 (or / m)
    gate: jax.Array  # Fs(q_k - q_i)
    self_values: jax.Array  # q_k = Q_k(s, a_k)
    cross_values: jax.Array | None  # Q_i(s, a_k) (Variant.cross)
    value: jax.Array | None  # [B] V(s), the literal advantages of Implementation II
    q_live: jax.Array | None  # [B] Q_i(s, mu_i(s)) with gradient into actor i (Variant.live_q)


@dataclass(frozen=True)
class Variant:
    """A collaborative loss, as ``--coop NAME`` names it.

    ``per_partner(terms) -> [n, B]``: the term whose batch mean, summed over the partners k != i, is L_i
    (``None``: no collaboration, the base method). ``label``: the report's name of "X with it" (``{X}``: the
    base method's title, ``{name}``: the variant's). ``cross``: it reads critic i on every partner's action
    (Q_i(s, a_k)); ``live_q``: it reads Q_i(s, mu_i(s)) with gradient; ``value_net``: ``--value-net train``
    fits V(s) (Eq. 10) beside it."""

    name: str
    per_partner: Callable | None
    label: str = "Our {X} ({name})"
    cross: bool = False
    live_q: bool = False
    value_net: bool = False

    @property
    def cooperates(self) -> bool:
        """It adds a collaborative loss (else the run is the base method's: ``--coop none``)."""
        return self.per_partner is not None

    def title(self, base: str) -> str:
        """The report's name of method ``base`` with this variant: "Our TD3 (II)"."""
        return self.label.format(X=base, name=self.name)


def _imitate_better(t: Terms) -> jax.Array:
    """II (Eqs. 8-9): imitate a_k where critic i rates it above a_i, i.e. A_ik > A_ii (strict, spec A10)."""
    assert t.cross_values is not None  # Variant.cross: coop_loss checked it
    advantage = sg(t.cross_values)  # Q_i(s, a_k): A_ik up to the V(s) that both sides share
    if t.value is not None:
        advantage = advantage - sg(t.value)[None]  # the literal A_ik = Q_i(s, a_k) - V(s)
    # else the target is a_i itself, whose squared distance is 0
    imitate = (advantage > advantage[t.i][None]).astype(t.gap.dtype)
    return t.gate * imitate * t.gap


def _critic_ablation(t: Terms) -> jax.Array:
    """max(0, sg[q_k] - Q_i(s, a_i)) = gate * (sg[q_k] - q_i), gradient through critic i into actor i."""
    assert t.q_live is not None  # Variant.live_q: coop_loss checked it
    return t.gate * (t.self_values - t.q_live[None])


_REGISTRY: dict[str, Variant] = {}
_MODULES: dict[str, str] = {}  # the module that registered each variant (this one for the built-ins)


def register(variant: Variant, replace: bool = False) -> Variant:
    """Add a variant; afterwards ``--coop NAME`` trains every method with it. A taken name is refused unless
    ``replace=True``; the registering module is recorded with every run of it (``module_of``)."""
    from coopac.rundir import check_name

    check_name(variant.name, "coop variant")
    if not replace and variant.name in _REGISTRY:
        raise ValueError(
            f"a coop variant named {variant.name!r} is already registered ({module_of(variant.name) or 'built in'}); "
            "choose another name, or pass replace=True"
        )
    _MODULES[variant.name] = sys._getframe(1).f_globals.get("__name__", "?")
    _REGISTRY[variant.name] = variant
    return variant


def get(name: str) -> Variant:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown coop variant {name!r}; choose one of {', '.join(_REGISTRY)}") from None


def names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def module_of(name: str) -> str | None:
    """The module that registered ``name``, None for a built-in variant."""
    module = _MODULES.get(name)
    return None if module == __name__ else module


register(Variant("none", None, label="{X}"))  # the base method alone
register(Variant("I", lambda t: t.gate * t.gap))  # Eq. 7
register(Variant("II", _imitate_better, cross=True, value_net=True))  # Eqs. 8-9
register(Variant("actor", lambda t: t.gap, label="Our Actor ({X})"))  # Table 2: no gate
register(Variant("critic", _critic_ablation, label="Our Critic ({X})", live_q=True))  # Table 2: via the critic
BUILT_IN = names()


def coop_loss(
    variant: str | Variant,
    i,
    a_live: jax.Array,
    actions: jax.Array,
    self_values: jax.Array,
    cross_values: jax.Array | None = None,
    value: jax.Array | None = None,
    q_live: jax.Array | None = None,
    reduction: str = "sum",
) -> jax.Array:
    """Collaborative loss L_i of actor ``i``.

    Args:
      variant: a registered ``Variant`` or its name: ``"none"``, ``"I"`` (Eq. 7), ``"II"`` (Eqs. 8-9),
        ``"actor"`` or ``"critic"`` (the Table 2 ablations, spec 3.4), or a plugin's.
      i: index of the actor being trained (may be a traced integer).
      a_live: [B, m] actor i's action mu_i(s), with gradient.
      actions: [n, B, m] every actor's current action (detached here).
      self_values: [n, B] q_k = Q_k(s, a_k) (detached here); they only gate.
      cross_values: [n, B] Q_i(s, a_k), critic i on every actor's action (``Variant.cross``: ``"II"``).
      value: optional [B] V(s) (``"II"`` only): subtracted from both advantages, it cancels (spec 3.3), so
        by default the indicator is Q_i(s, a_k) > Q_i(s, a_i); given, the literal A_ik > A_ii is used.
      q_live: [B] Q_i(s, mu_i(s)) with gradient into actor i (``Variant.live_q``: ``"critic"``).
      reduction: how the squared action gap reduces over the m action dims (spec A6): ``"sum"`` (the
        squared L2 norm, default) or ``"mean"`` (the norm / m, a scale that does not grow with m).

    Returns the scalar loss: sum over k != i of the batch mean.
    """
    v = get(variant) if isinstance(variant, str) else variant
    if v.per_partner is None:
        return jnp.zeros((), a_live.dtype)
    if reduction not in REDUCTIONS:
        raise ValueError(f"unknown reduction {reduction!r}; choose one of {', '.join(REDUCTIONS)}")
    if v.cross and cross_values is None:
        raise ValueError(f"coop {v.name!r} needs cross_values (Q_i(s, a_k))")
    if v.live_q and q_live is None:
        raise ValueError(f"coop {v.name!r} needs q_live (Q_i(s, mu_i(s)) with gradient)")
    actions, self_values = sg(actions), sg(self_values)
    reduce = jnp.sum if reduction == "sum" else jnp.mean
    gap = reduce((actions - a_live[None]) ** 2, axis=-1)  # [n, B] ||sg[a_k] - a_i||^2 (or / m)
    gate = heaviside_half(self_values - self_values[i][None])  # Fs(q_k - q_i), [n, B]
    return _sum_over_others(i, v.per_partner(Terms(i, gap, gate, self_values, cross_values, value, q_live)))
