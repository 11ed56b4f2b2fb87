"""DARC (Lyu et al., AAAI 2022; spec 2.3): double actors, double critics, a lambda-mix of the two actors'
clipped values as the shared target, a critic regulariser toward the other critic, and pair-by-pair
"cross" updates each on its own minibatch, without actor delay."""

import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, all_smoothed_next_actions


def darc_target(ctx: Ctx, p, key):
    """q_j = min_c Q'_c(s', a~_j) for every actor j (one shared noise); y = r + gamma (1-d) [lambda min_j q_j
    + (1 - lambda) max_j q_j]. The same formula for every pair."""
    actions = all_smoothed_next_actions(ctx, key)  # [n, B, m]
    q = jax.vmap(lambda a: ctx.target_q(a).min(axis=0))(actions)  # [n, B]
    lam = ctx.consts["lambda"]
    return ctx.bootstrap(lam * q.min(axis=0) + (1.0 - lam) * q.max(axis=0))


def darc_critic_loss(ctx: Ctx, p, pred, y):
    """MSE(Q_p, y) + nu * MSE(Q_p, sg[Q_k(s, a)]) averaged over the other critics k (one for n = 2)."""
    b = ctx.batch
    others = jax.lax.stop_gradient(ctx.online_q(b["obs"], b["action"]))  # [C, B]
    td = jnp.mean((pred[0] - y) ** 2)
    gaps = jnp.mean((pred[0][None] - others) ** 2, axis=-1)  # [C]
    mask = jnp.arange(others.shape[0]) != p
    reg = jnp.sum(jnp.where(mask, gaps, 0.0)) / jnp.maximum(mask.sum(), 1)
    return td + ctx.consts["nu"] * reg


PER_ENV = {  # per environment family (spec section 2)
    "HalfCheetah": {"lambda": 0.1},
    "Hopper": {"lambda": 0.15},
    "Walker2d": {"lambda": 0.1},
    "Ant": {"lambda": 0.25},
    "BipedalWalker": {"lambda": 0.4},
    "Humanoid": {"lambda": 0.05},
}


METHOD = Method(
    name="darc",
    title="DARC",
    actors=2,
    critics=2,
    wrapped_pairs=2,
    target=darc_target,
    critic_loss=darc_critic_loss,
    actor_delay=1,
    fresh_batch_per_pair=True,
    source="Lyu et al. 2022, official code dmksjfl/DARC (per-env lambda from its run.sh)",
    options={"lambda": "weight of the min in the lambda-mix", "nu": "critic regularisation"},
    ranges={"lambda": (0.0, 1.0), "nu": (0.0, None)},  # lambda is a convex weight
    constants={"lambda": 0.1, "nu": 0.005},
    per_env=PER_ENV,
)
