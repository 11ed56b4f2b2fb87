"""SW = SWTD3 (Saglam et al., Neural Processing Letters 2024; spec 2.6): TD3 whose target mixes the clipped
double-Q value with the actor's own critic by a stochastic weight beta ~ U[beta_lo, beta_high], where
beta_lo falls linearly from beta_high to alpha over training. The source has 2 critics; the seed calls it
triple-critic, so ``num_critics=3`` is offered (spec A27)."""

import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, with_critics


def beta_low(it, total_steps: int, beta_high: float, alpha: float):
    """beta_lo of the update that follows ``it`` updates, as in the official SWTD3 code: beta_high for the
    first; after update number c (its counter, incremented *before* the update) it is set to
    beta_high - (beta_high - alpha) (c + 1) / T_max, so the update after ``it >= 1`` updates uses (it + 1)."""
    return jnp.where(it == 0, beta_high, beta_high - (beta_high - alpha) * (it + 1) / total_steps)


def sw_target(ctx: Ctx, p, key):
    """y = r + gamma (1-d) [beta min_j Q'_j(s', a~_p) + (1 - beta) Q'_p(s', a~_p)], one beta per update."""
    k_noise, k_beta = jax.random.split(key)
    hi = ctx.consts["beta_high"]
    lo = beta_low(ctx.it, ctx.cfg.steps, hi, ctx.consts["alpha"])
    beta = jax.random.uniform(k_beta, (), minval=lo, maxval=hi)
    q = ctx.target_q(ctx.smoothed_next_action(p, k_noise))  # [C, B]
    return ctx.bootstrap(beta * q.min(axis=0) + (1.0 - beta) * q[p])


def configure(method: Method, consts: dict) -> Method:
    return with_critics(method, consts["num_critics"])


METHOD = Method(
    name="sw",
    title="SW",
    actors=1,
    critics=2,
    wrapped_pairs=2,
    target=sw_target,
    actor_delay=2,
    configure=configure,
    reads_budget=True,  # beta_lo falls over --steps
    source="Saglam et al. 2024b (SWTD3), official code baturaysaglam/SWTD3",
    options={
        "beta_high": "upper end of the beta range",
        "alpha": "final lower end",
        "num_critics": "2 (source) or 3 (the seed's triple-critic reading)",
    },
    constants={"beta_high": 0.5, "alpha": 0.05, "num_critics": 2},
)
