"""GD3 (Lyu et al., Neurocomputing 2023; spec 2.5): SD3 with a general activation in place of exp.

Weights g(Delta_k) of Delta_k = q_k - max_l q_l <= 0, y = r + gamma (1-d) sum_k g q_k / sum_k g:
  exponential  g = root ** (beta Delta + bias)   (root e: SD3's softmax)
  poly         g = |alpha Delta| ** beta + bias  (README default: beta 2, alpha 0.05; note it weights the
                                                  *lower* samples more, spec 2.5 note ii)
  tanh         g = 1 + tanh(beta Delta) + bias
  relu         g = beta Delta + bias             (the official code's "ReLU" operator and spec 2.5: no clamp,
                                                  so with bias 0 the weights are <= 0 and their ratios favour
                                                  the *lower* samples, in proportion to their gap to the max)
All weights equal to 0 (poly or relu with bias 0 on equal samples) falls back to the plain mean instead of
0/0. (relu's g is not clamped at 0: with bias 0 a clamp would make every weight 0, the plain mean, and beta
inert.) The per-task activations of the paper could not be read (spec Q3): poly/2 is the default for all."""

import jax.numpy as jnp

from coopac.methods.base import Ctx, Method, sampled_min_q, weighted_mean_over_samples

ACTIVATIONS = ("exponential", "poly", "tanh", "relu")


def activation_weights(delta, consts):
    kind, beta, bias = consts["activation"], consts["beta"], consts["bias"]
    if kind == "exponential":
        return jnp.exp((beta * delta + bias) * jnp.log(consts["root"]))
    if kind == "poly":
        return jnp.abs(consts["alpha"] * delta) ** beta + bias
    if kind == "tanh":
        return 1.0 + jnp.tanh(beta * delta) + bias
    if kind == "relu":
        return beta * delta + bias
    raise ValueError(f"gd3: unknown activation {kind!r}; choose one of {', '.join(ACTIVATIONS)}")


def gd3_target(ctx: Ctx, p, key):
    q, _ = sampled_min_q(ctx, p, key, ctx.consts["samples"])
    weights = activation_weights(q - q.max(axis=0, keepdims=True), ctx.consts)
    return ctx.bootstrap(weighted_mean_over_samples(q, weights))


METHOD = Method(
    name="gd3",
    title="GD3",
    actors=2,
    critics=2,
    wrapped_pairs=2,
    target=gd3_target,
    actor_delay=1,
    fresh_batch_per_pair=True,
    confidence="medium",
    source="Lyu et al. 2023, official code dmksjfl/GD3 (README command: poly, beta 2)",
    options={
        "activation": "exponential, poly, tanh or relu",
        "beta": "activation slope/exponent",
        "alpha": "poly scale",
        "bias": "activation bias",
        "root": "exponential base",
        "samples": "K target samples",
    },
    choices={"activation": ACTIVATIONS},
    ranges={"samples": (1, None)},  # K >= 1 sampled target actions
    constants={"activation": "poly", "beta": 2.0, "alpha": 0.05, "bias": 0.0, "root": 2.718281828459045, "samples": 50},
)
