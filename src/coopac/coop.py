"""The paper's contribution: the competition (``select_pair``: which pair acts) and the collaborative loss
(``coop_loss``, seed Eqs. 7-9, spec section 3).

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

import jax
import jax.numpy as jnp

from coopac import nets

VARIANTS = ("none", "I", "II", "actor", "critic")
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


def heaviside_half(x: jax.Array) -> jax.Array:
    """Fs(x) = (sgn(x) + 1) / 2: 1 for x > 0, 0 for x < 0, 1/2 at an exact tie (spec A5)."""
    return 0.5 * (jnp.sign(x) + 1.0)


def _sum_over_others(i, per_k: jax.Array) -> jax.Array:
    """sum_{k != i} of a per-partner batch mean: per_k is [n, B]."""
    others = jnp.arange(per_k.shape[0]) != i
    return jnp.sum(jnp.where(others, per_k.mean(axis=1), 0.0))


def coop_loss(
    variant: str,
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
      variant: ``"none"``, ``"I"`` (Eq. 7), ``"II"`` (Eqs. 8-9), ``"actor"`` or ``"critic"`` (the Table 2
        ablations, spec 3.4).
      i: index of the actor being trained (may be a traced integer).
      a_live: [B, m] actor i's action mu_i(s), with gradient.
      actions: [n, B, m] every actor's current action (detached here).
      self_values: [n, B] q_k = Q_k(s, a_k) (detached here); they only gate.
      cross_values: [n, B] Q_i(s, a_k), critic i on every actor's action (``"II"`` only).
      value: optional [B] V(s) (``"II"`` only): subtracted from both advantages, it cancels (spec 3.3), so
        by default the indicator is Q_i(s, a_k) > Q_i(s, a_i); given, the literal A_ik > A_ii is used.
      q_live: [B] Q_i(s, mu_i(s)) with gradient into actor i (``"critic"`` only).
      reduction: how the squared action gap reduces over the m action dims (spec A6): ``"sum"`` (the
        squared L2 norm, default) or ``"mean"`` (the norm / m, a scale that does not grow with m).

    Returns the scalar loss: sum over k != i of the batch mean.
    """
    if variant == "none":
        return jnp.zeros((), a_live.dtype)
    if reduction not in REDUCTIONS:
        raise ValueError(f"unknown reduction {reduction!r}; choose one of {', '.join(REDUCTIONS)}")
    actions, self_values = sg(actions), sg(self_values)
    reduce = jnp.sum if reduction == "sum" else jnp.mean
    gap = reduce((actions - a_live[None]) ** 2, axis=-1)  # [n, B] ||sg[a_k] - a_i||^2 (or / m)
    gate = heaviside_half(self_values - self_values[i][None])  # Fs(q_k - q_i), [n, B]
    if variant == "I":
        return _sum_over_others(i, gate * gap)
    if variant == "actor":
        return _sum_over_others(i, gap)
    if variant == "II":
        if cross_values is None:
            raise ValueError("coop 'II' needs cross_values (Q_i(s, a_k))")
        advantage = sg(cross_values)  # Q_i(s, a_k): A_ik up to the V(s) that both sides share
        if value is not None:
            advantage = advantage - sg(value)[None]  # the literal A_ik = Q_i(s, a_k) - V(s)
        # Strict '>' (spec A10): imitate a_k only when critic i rates it above a_i; else the target is
        # a_i itself, whose squared distance is 0.
        imitate = (advantage > advantage[i][None]).astype(gap.dtype)
        return _sum_over_others(i, gate * imitate * gap)
    if variant == "critic":
        if q_live is None:
            raise ValueError("coop 'critic' needs q_live (Q_i(s, mu_i(s)) with gradient)")
        # max(0, sg[q_k] - Q_i(s, a_i)) = gate * (sg[q_k] - q_i), gradient through critic i into actor i.
        return _sum_over_others(i, gate * (self_values - q_live[None]))
    raise ValueError(f"unknown coop variant {variant!r}; choose one of {', '.join(VARIANTS)}")
