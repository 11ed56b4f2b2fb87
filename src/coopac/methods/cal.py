"""CAL = SDQ-CAL (Li et al. 2022, arXiv 2205.03819; spec 2.2): two actors without target actors, two
critics with targets, cross-critic "simultaneous double Q" targets plus a conservative advantage-learning
bonus, a joint update of both pairs every iteration, and selection by the *sum* of the critics."""

import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method


def cal_target(ctx: Ctx, p, key):
    """y_p = r + c_p + gamma (1-d) min_{j != p} Q'_j(s', clip(mu_p(s') + eps')),
    c_p = beta (min_j Q'_j(s, a) - Q'_p(s, clip(mu_p(s) + eps))) (``pure_al``: Q'_p(s, a) instead of the min).

    The two noises (current and next state) are drawn from ``key`` and so shared by every pair of a joint
    update, as in the official code."""
    k_now, k_next = jax.random.split(key)
    b, beta = ctx.batch, ctx.consts["beta"]
    a_hat = jnp.clip(ctx.target_policy(p, b["obs"]) + ctx.smoothing_noise(k_now, b["action"].shape), -1, 1)
    a_next = ctx.smoothed_next_action(p, k_next)
    q_data = ctx.target_q(b["action"], obs=b["obs"])  # [C, B]
    q_hat = ctx.target_q(a_hat, obs=b["obs"])[p]
    anchor = q_data[p] if ctx.consts["pure_al"] else q_data.min(axis=0)
    bonus = beta * (anchor - q_hat)
    q_next = ctx.target_q(a_next)  # [C, B]
    others = jnp.arange(q_next.shape[0]) != p
    cross = jnp.where(others[:, None], q_next, jnp.inf).min(axis=0)
    return b["reward"] + bonus + b["discount"] * cross


METHOD = Method(
    name="cal",
    title="CAL",
    actors=2,
    critics=2,
    wrapped_pairs=2,
    target=cal_target,
    actor_delay=1,
    simultaneous=True,
    target_actors=False,
    selection="critic_sum",
    source="Li et al. 2022 (SDQ-CAL), official code LQNew/SDQ-CAL",
    notes="native gamma 0.98 is replaced by the protocol's 0.99 (spec A22)",
    options={
        "beta": "conservative advantage-learning coefficient",
        "pure_al": "bonus beta (Q'_p(s,a) - Q'_p(s,a^_p)) instead of the min of the critics",
    },
    constants={"beta": 0.019, "pure_al": False},
)
