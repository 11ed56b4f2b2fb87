"""Auxiliary state-value networks, one mechanism for Implementation II's V (Eq. 10) and N-Step's V_N.

An ``AuxNet`` is a network V(s) (an MLP ``obs_dim -> hidden -> 1``) with its own Adam (``--lr-value``), fitted
by one step of MSE(V(s), target) per training iteration on the first minibatch's states, at one fixed point
of the update (``stage``): ``"before"`` the pairs, on a target of its own (``target(ctx, state)``; N-Step's
bootstrap through V_N's target copy), or ``"after"`` them, on the target the pair steps computed (``v_hat``;
Implementation II's min(Q~, Q^)). With ``polyak`` it keeps a target copy that follows it with the other
target networks. Its state is ``TrainState.aux[name]`` = {"params", "opt"[, "target"]}; the method hooks
read its online parameters as ``ctx.aux[name]``. The learner iterates ``Method.aux`` and, for a variant with
``value_net`` under ``--value-net train``, ``V``.

V regresses on min(Q~, Q^): Q^ is the critic target the pair step computed (reused, not evaluated again),
Q~ the same target rule with the current critics (the critics that target saw). V is never read: it cancels
from Eq. 8 (see ``coopac.coop``), so ``--value-net skip``, the default, builds none and computes the same
actors, critics and targets. Where it is fitted (spec A13): once per iteration, on one minibatch. With one
shared minibatch the target is the min over pairs; where each pair draws its own (DARC, SD3, GD3), V fits
the first pair's minibatch and that pair's min(Q~, Q^): the min over pairs would need every other pair's
target on it (K = 50 samples each for SD3 and GD3).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from coopac import nets

sg = jax.lax.stop_gradient


@dataclasses.dataclass(frozen=True)
class AuxNet:
    """An auxiliary state-value network of the update (this module's docstring)."""

    name: str  # its key in TrainState.aux and Ctx.aux
    metric: str  # the name of its loss in the update's metrics
    stage: str  # "before" the pairs (on ``target``) or "after" them (on the pairs' v_hat)
    target: Callable | None = None  # "before": (ctx, state) -> regression target [B]
    polyak: bool = False  # a target copy follows it with the other target networks
    hidden: str = "hidden"  # the Config field of its hidden layer sizes


def init(net: AuxNet, key: jax.Array, obs_dim: int, cfg) -> dict:
    """A fresh state of ``net``: parameters, Adam state and, with ``polyak``, the target copy."""
    params = nets.mlp_init(key, nets.value_sizes(obs_dim, list(getattr(cfg, net.hidden))))
    state = {"params": params, "opt": optax.adam(cfg.lr_value).init(params)}
    if net.polyak:
        state["target"] = jax.tree.map(lambda x: jnp.array(x, copy=True), params)
    return state


def fit(cfg, state: dict, obs, target) -> tuple[jax.Array, dict]:
    """One Adam step of MSE(V(obs), target) (``obs [..., B, o]``, ``target [..., B]``). Returns (loss, state)."""

    def loss_fn(vp):
        return jnp.mean((nets.value_apply(vp, obs) - target) ** 2)

    loss, params, opt = nets.optimiser_step(optax.adam(cfg.lr_value), loss_fn, state["params"], state["opt"])
    return loss, dict(state, params=params, opt=opt)


def soft_update(state: dict, tau: float) -> dict:
    """The Polyak step of a ``polyak`` net's target copy."""
    return dict(state, target=nets.soft_update(state["target"], state["params"], tau))


def target(method, ctx, p, key, y):
    """V's min(Q~, Q^) [B] for pair ``p`` (or [n, B] for every pair, ``p=None``): ``y`` is Q^, the critic target
    computed with ``key``; Q~ is the same rule with ``ctx``'s current critics, the only new work."""
    now = ctx.replace(critic_target=ctx.critic)
    if p is None:
        q_tilde = jax.vmap(lambda i: method.target(now, i, key))(jnp.arange(ctx.n_actors))
    else:
        q_tilde = method.target(now, p, key)
    return jnp.minimum(y, sg(q_tilde))


V = AuxNet(name="v", metric="value_loss", stage="after", hidden="value_hidden")
