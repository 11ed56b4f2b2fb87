"""SD3 (Pan et al., NeurIPS 2020; spec 2.4): double actors and critics, the softmax operator over K = 50
smoothed target actions instead of the max, pair-by-pair updates on fresh minibatches, no actor delay."""

import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, sampled_min_q, softmax_operator


def sd3_target(ctx: Ctx, p, key):
    """y_p = r + gamma (1-d) S_beta(q), q_k = min_j Q'_j(s', clip(mu'_p(s') + eps_k)), k = 1..K (one batched
    evaluation of K*B actions). ``importance_sampling`` divides w_k by the Gaussian density of the
    unclipped noise (off by default, as in the official code)."""
    q, raw = sampled_min_q(ctx, p, key, ctx.consts["samples"])
    log_prior = None
    if ctx.consts["importance_sampling"]:
        log_prior = jnp.sum(raw**2, axis=-1) / (2.0 * ctx.cfg.target_noise**2)  # -log N(raw) + const
    return ctx.bootstrap(softmax_operator(q, ctx.consts["beta"], log_prior))


PER_ENV = {  # per environment family (spec section 2)
    "Ant": {"beta": 0.001},
    "HalfCheetah": {"beta": 0.005},
    "Hopper": {"beta": 0.05},
    "Walker2d": {"beta": 0.1},
    "Humanoid": {"beta": 0.05},
    "BipedalWalker": {"beta": 0.05},
    "LunarLanderContinuous": {"beta": 0.5},
    "Swimmer": {"beta": 500.0},
}


METHOD = Method(
    name="sd3",
    title="SD3",
    actors=2,
    critics=2,
    wrapped_pairs=2,
    target=sd3_target,
    actor_delay=1,
    fresh_batch_per_pair=True,
    source="Pan et al. 2020, official code ling-pan/SD3 (per-env beta, its lookup-table typos fixed)",
    options={
        "beta": "softmax inverse temperature",
        "samples": "K target samples",
        "importance_sampling": "divide the weights by the noise density",
    },
    ranges={"samples": (1, None)},  # K >= 1 sampled target actions
    constants={"beta": 0.001, "samples": 50, "importance_sampling": False},
    per_env=PER_ENV,
)
