"""OSQ = AC-Off-POC (Saglam et al. 2024a, arXiv 2208.00755; spec 2.9): TD3 whose critic and actor losses
are scaled by a batch-level similarity weight w = exp(-D) between the distribution of the action gaps
a_j - mu(s_j) and the exploration noise N(0, sigma_ref^2 I), D the symmetric Gaussian KL divergence.

Default: the paper's intent (unnormalised w times the loss). ``normalize=true`` reproduces the official
code, where w cancels and the method equals TD3 exactly (w = 1 here)."""

import jax
import jax.numpy as jnp
import jax.scipy.linalg

from coopac.methods.base import Ctx, Method, min_over_critics_target, mse_critic_loss

# A covariance counts as singular when a Cholesky pivot squared falls below this fraction of the largest
# variance. Singular in exact arithmetic (an action dim constant over the batch) comes out of float32 with a
# pivot^2 near 1e-16 of the scale and, by determinant sign alone, looked valid with w ~ 0.
RELATIVE_PIVOT_FLOOR = 1e-6


def gaussian_similarity(gaps: jax.Array, ref_variance: float) -> jax.Array:
    """w = exp(-(KL(P||R) + KL(R||P)) / 2), P = N(mean, biased cov) of ``gaps`` [B, m], R = N(0, v I).
    1 when the covariance is singular (as the official code does when its Gaussian fails), decided by the
    Cholesky pivots against ``RELATIVE_PIVOT_FLOOR`` rather than the determinant's sign."""
    m = gaps.shape[-1]
    mu = gaps.mean(axis=0)
    centred = gaps - mu
    cov = centred.T @ centred / gaps.shape[0]
    chol = jnp.linalg.cholesky(cov)
    pivots = jnp.diagonal(chol) ** 2
    ok = jnp.all(jnp.isfinite(chol)) & (jnp.min(pivots) > RELATIVE_PIVOT_FLOOR * jnp.max(jnp.diagonal(cov)))
    chol = jnp.where(ok, chol, jnp.eye(m, dtype=cov.dtype))  # any valid factor keeps the dead branch finite
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    cov_inv = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(m, dtype=cov.dtype))
    kl_pr = 0.5 * (jnp.trace(cov) / ref_variance + mu @ mu / ref_variance - m + m * jnp.log(ref_variance) - logdet)
    kl_rp = 0.5 * (ref_variance * jnp.trace(cov_inv) + mu @ cov_inv @ mu - m + logdet - m * jnp.log(ref_variance))
    divergence = 0.5 * (kl_pr + kl_rp)
    ok = ok & jnp.isfinite(divergence)
    return jax.lax.stop_gradient(jnp.where(ok, jnp.exp(-jnp.where(ok, divergence, 0.0)), 1.0))


def batch_weight(ctx: Ctx, p):
    if ctx.consts["normalize"]:
        return jnp.ones(())
    b = ctx.batch
    gaps = b["action"] - ctx.policy(p, b["obs"])
    return gaussian_similarity(gaps, ctx.consts["ref_variance"])


def osq_critic_loss(ctx: Ctx, p, pred, y):
    return batch_weight(ctx, p) * mse_critic_loss(ctx, p, pred, y)


METHOD = Method(
    name="osq",
    title="OSQ",
    actors=1,
    critics=2,
    wrapped_pairs=2,
    target=min_over_critics_target,
    critic_loss=osq_critic_loss,
    actor_weight=batch_weight,
    actor_delay=2,
    source="Saglam et al. 2024a (AC-Off-POC), official code baturaysaglam/AC-Off-POC",
    notes="the official code normalises w away (== TD3); default is the paper's unnormalised weight",
    options={
        "normalize": "true: official code, w cancels (== TD3)",
        "ref_variance": "variance of the reference Gaussian, as the script's",
    },
    constants={"normalize": False, "ref_variance": 0.1},
)
