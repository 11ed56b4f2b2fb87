"""OSQ = AC-Off-POC (Saglam et al. 2024a, arXiv 2208.00755; spec 2.9): TD3 whose critic and actor losses
are scaled by a batch-level similarity weight w = exp(-D) between the distribution of the action gaps
a_j - mu(s_j) and the exploration noise N(0, sigma_ref^2 I), D the symmetric Gaussian KL divergence.

Default: the paper's intent (unnormalised w times the loss). ``normalize=true`` reproduces the official
code, where w cancels and the method equals TD3 exactly (w = 1 here)."""
import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, min_over_critics_target, mse_critic_loss


def gaussian_similarity(gaps: jax.Array, ref_variance: float) -> jax.Array:
    """w = exp(-(KL(P||R) + KL(R||P)) / 2), P = N(mean, biased cov) of ``gaps`` [B, m], R = N(0, v I).
    1 when the covariance is singular (as the official code does when its Gaussian fails)."""
    m = gaps.shape[-1]
    mu = gaps.mean(axis=0)
    centred = gaps - mu
    cov = centred.T @ centred / gaps.shape[0]
    sign, logdet = jnp.linalg.slogdet(cov)
    cov_inv = jnp.linalg.inv(cov)
    kl_pr = 0.5 * (jnp.trace(cov) / ref_variance + mu @ mu / ref_variance - m + m * jnp.log(ref_variance) - logdet)
    kl_rp = 0.5 * (ref_variance * jnp.trace(cov_inv) + mu @ cov_inv @ mu - m + logdet - m * jnp.log(ref_variance))
    divergence = 0.5 * (kl_pr + kl_rp)
    ok = (sign > 0) & jnp.isfinite(divergence)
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
    options={"normalize": "true: official code, w cancels (== TD3)",
             "ref_variance": "variance of the reference Gaussian (0.1, as the script)"},
)
