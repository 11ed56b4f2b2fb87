"""Implementation II's value network V (Eq. 10), a hook of the update used only with ``--value-net train``.

V(s) regresses on min(Q~, Q^): Q^ is the critic target the pair step computed (reused, not evaluated again),
Q~ the same target rule with the current critics (the critics that target saw). V is never read: it cancels
from Eq. 8 (see ``coopac.coop``), so ``--value-net skip``, the default, builds none and computes the same
actors, critics and targets.

Where it is fitted (spec A13): once per iteration, on one minibatch. With one shared minibatch the target is
the min over pairs; where each pair draws its own (DARC, SD3, GD3), V fits the first pair's minibatch and
that pair's min(Q~, Q^): the min over pairs would need every other pair's target on it (K = 50 samples
each for SD3 and GD3).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from coopac import nets

sg = jax.lax.stop_gradient


def init(key: jax.Array, obs_dim: int, hidden, optimiser):
    """(parameters, optimiser state) of a fresh V: an MLP ``obs_dim -> hidden -> 1``."""
    params = nets.mlp_init(key, nets.value_sizes(obs_dim, list(hidden)))
    return params, optimiser.init(params)


def target(method, ctx, p, key, y):
    """min(Q~, Q^) [B] for pair ``p`` (or [n, B] for every pair, ``p=None``): ``y`` is Q^, the critic target
    computed with ``key``; Q~ is the same rule with ``ctx``'s current critics, the only new work."""
    now = ctx.replace(critic_target=ctx.critic)
    if p is None:
        q_tilde = jax.vmap(lambda i: method.target(now, i, key))(jnp.arange(ctx.n_actors))
    else:
        q_tilde = method.target(now, p, key)
    return jnp.minimum(y, sg(q_tilde))


def step(optimiser, params, opt_state, obs, v_hat):
    """One Adam step of V on MSE(V(s), v_hat): ``obs [1, B, o]``, ``v_hat [1, B]``. Returns (loss, params,
    optimiser state)."""

    def loss_fn(vp):
        return jnp.mean((nets.value_apply(vp, obs) - v_hat) ** 2)

    return nets.optimiser_step(optimiser, loss_fn, params, opt_state)
