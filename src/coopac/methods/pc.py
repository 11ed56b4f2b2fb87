"""PC (Xu et al. 2024) -- a RECONSTRUCTION (spec 2.10, confidence low).

Probably "Policy Correction and State-Conditioned Action Evaluation for Few-Shot Lifelong Deep RL"
(IEEE TNNLS 2024), of which only the abstract was available. coopac's single-task reading: TD3 plus
  (b) ``softmax_target``: an SD3-style softmax over K smoothed target actions (beta from SD3's table);
  (c) ``discrepancy_weight``: per-sample critic weights omega_j = exp(-||a_j - mu(s_j)||^2 / (2 m sigma_e^2)),
      sigma_e the exploration std, self-normalised to mean 1, so transitions far from the current policy
      count less ("policy correction").
Both switches off is TD3. Treat PC numbers as those of this reconstruction."""

import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, min_over_critics_target, sampled_min_q, softmax_operator
from coopac.methods.sd3 import PER_ENV as SD3_PER_ENV


def pc_target(ctx: Ctx, p, key):
    if not ctx.consts["softmax_target"]:
        return min_over_critics_target(ctx, p, key)
    q, _ = sampled_min_q(ctx, p, key, ctx.consts["samples"])
    return ctx.bootstrap(softmax_operator(q, ctx.consts["beta"]))


def proximity_weights(actions, policy_actions, sigma: float):
    """omega_j = exp(-||a_j - mu(s_j)||^2 / (2 m sigma^2)), normalised to mean 1 over the batch."""
    m = actions.shape[-1]
    w = jnp.exp(-jnp.sum((actions - policy_actions) ** 2, axis=-1) / (2.0 * m * sigma**2))
    return jax.lax.stop_gradient(w / jnp.maximum(w.mean(), 1e-12))


def pc_critic_loss(ctx: Ctx, p, pred, y):
    b = ctx.batch
    if ctx.consts["discrepancy_weight"]:
        policy = ctx.policy(p, b["obs"])
        w = proximity_weights(b["action"], policy, ctx.cfg.explore_noise)
    else:
        w = jnp.ones_like(y)
    return jnp.sum(jnp.mean(w[None] * (pred - y[None]) ** 2, axis=-1))


METHOD = Method(
    name="pc",
    title="PC",
    actors=1,
    critics=2,
    wrapped_pairs=2,
    target=pc_target,
    critic_loss=pc_critic_loss,
    actor_delay=2,
    confidence="low (reconstruction)",
    source="probably Xu et al. 2024 (TNNLS), abstract only; reconstruction of spec 2.10",
    options={
        "softmax_target": "SD3-style softmax target",
        "discrepancy_weight": "policy-proximity critic weights",
        "beta": "softmax beta, SD3's per-env values",
        "samples": "K samples",
    },
    ranges={"samples": (1, None)},  # K >= 1 sampled target actions
    constants={"softmax_target": True, "discrepancy_weight": True, "beta": 0.001, "samples": 50},
    per_env={family: {"beta": row["beta"]} for family, row in SD3_PER_ENV.items()},  # spec 2.10
)
