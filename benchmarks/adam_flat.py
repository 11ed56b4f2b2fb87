"""Adam over one flattened parameter vector against Adam per leaf (what the learner does): is it bit-identical,
and what could it save in a step at most?

    taskset -c 0 python benchmarks/adam_flat.py [--calls 2000 --rounds 5]

The networks of one Our TD3/SW pair layout at HalfCheetah-v5 sizes: 2 stacked critics (23 -> 256 -> 256 -> 1)
and 2 stacked actors (17 -> 256 -> 256 -> 6), each stack with its own vmapped Adam state, as in the learner.
Per round, each variant's jitted "Adam update + apply" of both stacks runs ``--calls`` times back to back
(interleaved variants, so drift hits both); the figure is the median over rounds of the mean call time.
``flat`` ravels every stack's parameters, gradients and moments into one vector per stack
(``jax.flatten_util.ravel_pytree``) for the update and unravels them after: the same element-wise
arithmetic, in fewer, larger kernels.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from common import save
from jax.flatten_util import ravel_pytree

from coopac import nets


def stacks(key):
    k1, k2 = jax.random.split(key)
    critic = nets.stacked_init(k1, 2, nets.critic_sizes(17, 6, [256, 256]))
    actor = nets.stacked_init(k2, 2, nets.actor_sizes(17, 6, [256, 256]))
    return {"critic": critic, "actor": actor}


def per_leaf(opt):
    def step(params, grads, state):
        out, new_state = {}, {}
        for name in params:
            updates, new_state[name] = jax.vmap(opt.update)(grads[name], state[name], params[name])
            out[name] = optax.apply_updates(params[name], updates)
        return out, new_state

    return jax.jit(step, donate_argnums=(0, 2))


def flat(opt, template):
    unravel = {name: jax.vmap(ravel_pytree(nets.index(tree, 0))[1]) for name, tree in template.items()}
    ravel = jax.vmap(lambda t: ravel_pytree(t)[0])

    def step(params, grads, state):
        out, new_state = {}, {}
        for name in params:
            p, g = ravel(params[name]), ravel(grads[name])
            is_tree = lambda x: isinstance(x, dict)  # noqa: E731  (the moments are parameter-shaped dicts)
            s = jax.tree.map(lambda x: ravel(x) if is_tree(x) else x, state[name], is_leaf=is_tree)
            updates, s = jax.vmap(opt.update)(g, s, p)
            out[name] = unravel[name](optax.apply_updates(p, updates))
            new_state[name] = jax.tree.map(
                lambda x: unravel[name](x) if x.ndim == 2 else x, s, is_leaf=lambda x: hasattr(x, "ndim")
            )
        return out, new_state

    return jax.jit(step, donate_argnums=(0, 2))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    opt = optax.adam(3e-4)
    params = stacks(jax.random.PRNGKey(0))
    grads = jax.tree.map(lambda x: jax.random.normal(jax.random.PRNGKey(1), x.shape), params)
    init = lambda p: {n: jax.vmap(opt.init)(t) for n, t in p.items()}  # noqa: E731
    copy = lambda t: jax.tree.map(lambda x: jnp.array(x, copy=True), t)  # noqa: E731
    fns = {"per_leaf": per_leaf(opt), "flat": flat(opt, params)}

    # bit-identity over 50 steps on changing gradients
    results = {}
    for name, fn in fns.items():
        p, s = copy(params), init(params)
        for i in range(50):
            g = jax.tree.map(lambda x, i=i: x * (1.0 + 0.01 * i), grads)
            p, s = fn(p, g, s)
        results[name] = jax.device_get((p, s))
    same = all(
        np.array_equal(a, b) for a, b in zip(jax.tree.leaves(results["per_leaf"]), jax.tree.leaves(results["flat"]))
    )

    times = {name: [] for name in fns}
    state = {name: (copy(params), init(params)) for name in fns}
    for _ in range(args.rounds):
        for name, fn in fns.items():
            p, s = state[name]
            p, s = fn(p, grads, s)
            jax.block_until_ready(p)
            t0 = time.perf_counter()
            for _ in range(args.calls):
                p, s = fn(p, grads, s)
            jax.block_until_ready(p)
            times[name].append((time.perf_counter() - t0) / args.calls)
            state[name] = (p, s)
    us = {name: 1e6 * statistics.median(ts) for name, ts in times.items()}
    print(f"bit-identical after 50 steps: {same}")
    for name in fns:
        each = ", ".join(f"{1e6 * t:.1f}" for t in times[name])
        print(f"{name}: {us[name]:.1f} us per update of both stacks (rounds: {each})")
    out = {"bit_identical": same, "us_per_call": us, "rounds_s": times, "calls": args.calls}
    print("saved", save("adam_flat", out))


if __name__ == "__main__":
    main()
