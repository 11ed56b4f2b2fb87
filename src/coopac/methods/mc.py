"""MC (Yin et al. 2024) -- a RECONSTRUCTION (spec 2.7, confidence low).

No paper text or code of this method was found. The seed only says it is a multi-critic (triple-critic)
method that combines its critics' target values. coopac's reading: one actor, N = 3 critics, target
r + gamma (1-d) C(Q'_1, ..., Q'_N) at the smoothed target action, with combiner C:
  min      Maxmin-style; equals TD3 at N = 2 (default)
  mean     the average of the critics
  redq     min of a random pair of critics, drawn per update (REDQ-style, M = 2)
  triplet  beta min(Q'_1, Q'_2) + (1 - beta) Q'_3
Treat MC numbers as those of this reconstruction, not of the paper's method."""

import jax
import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, with_critics

COMBINERS = ("min", "mean", "redq", "triplet")


def combine(q, consts, key):
    """Combine target values q [C, B] into one [B]."""
    kind = consts["combiner"]
    if kind == "min":
        return q.min(axis=0)
    if kind == "mean":
        return q.mean(axis=0)
    if kind == "redq":
        pair = jax.random.choice(key, q.shape[0], (2,), replace=False)
        return q[pair].min(axis=0)
    if kind == "triplet":
        beta = consts["triplet_beta"]
        return beta * jnp.minimum(q[0], q[1]) + (1.0 - beta) * q[2]
    raise ValueError(f"mc: unknown combiner {kind!r}; choose one of {', '.join(COMBINERS)}")


def mc_target(ctx: Ctx, p, key):
    k_noise, k_pick = jax.random.split(key)
    q = ctx.target_q(ctx.smoothed_next_action(p, k_noise))
    return ctx.bootstrap(combine(q, ctx.consts, k_pick))


def configure(method: Method, consts: dict) -> Method:
    if consts["combiner"] == "triplet" and int(consts["num_critics"]) != 3:
        raise ValueError(f"mc: the triplet combiner needs num_critics=3, got {consts['num_critics']}")
    return with_critics(method, consts["num_critics"])


METHOD = Method(
    name="mc",
    title="MC",
    actors=1,
    critics=3,
    wrapped_pairs=3,
    target=mc_target,
    actor_delay=2,
    configure=configure,
    confidence="low (reconstruction)",
    source="not found; reconstruction of spec 2.7",
    options={
        "num_critics": "number of critics",
        "combiner": "min, mean, redq or triplet",
        "triplet_beta": "beta of the triplet combiner",
    },
    choices={"combiner": COMBINERS},
    constants={"num_critics": 3, "combiner": "min", "triplet_beta": 0.5},
)
