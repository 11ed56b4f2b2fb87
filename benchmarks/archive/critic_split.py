"""Can a TD3 step use the second CPU core by splitting the critics across two XLA host devices?

    python benchmarks/critic_split.py                 # HalfCheetah-v5 sizes, 400 timed calls, 3 repeats

On two cores XLA runs a TD3 step only 1.3-1.6x faster than on one (``step_profile.py`` with and without
``taskset -c 0``). TD3's two critics are independent but for the ``min`` in the target, so this script writes
one TD3 iteration (target, critic step, every 2nd iteration the actor step and the soft target updates; Adam
everywhere) twice:

* ``single``: one jitted function on one device, the critics as a stacked axis (what coopac's learner does);
* ``split``: the same function under ``shard_map`` on a 2-device mesh (``--xla_force_host_platform_device_count
  =2``), critic j on device j. Each device evaluates its target critic, one ``pmin`` forms the clipped double-Q
  target, each device steps its own critic. On actor iterations an ``all_gather`` hands both devices the first
  critic (TD3's Q_1), each takes the actor gradient on half the batch, and one ``pmean`` joins the halves, so
  the actor stays replicated and bit-identical on both devices.

Both run in the same process, interleaved, on random data of the right shapes (the cost does not depend on the
values); the figure is the mean time per call (donated state, blocked on the result every call, like the
trainer's one host round trip per env step), median over ``--repeats`` rounds. A prototype to decide whether a
sharded learner is worth building, not a code path of coopac.
"""

from __future__ import annotations

import os
import sys

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P

from coopac import nets  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/common.py
from common import save  # noqa: E402

GAMMA, TAU, NOISE, CLIP = 0.99, 0.005, 0.2, 0.5
adam = optax.adam(1e-3)


def init(key, obs_dim, act_dim, hidden=(256, 256)):
    ka, kc = jax.random.split(key)
    actor = nets.mlp_init(ka, nets.actor_sizes(obs_dim, act_dim, list(hidden)))
    critic = nets.stacked_init(kc, 2, nets.critic_sizes(obs_dim, act_dim, list(hidden)))
    return {
        "actor": actor,
        "actor_t": jax.tree.map(jnp.copy, actor),
        "actor_opt": adam.init(actor),
        "critic": critic,
        "critic_t": jax.tree.map(jnp.copy, critic),
        "critic_opt": jax.vmap(adam.init)(critic),
        "key": jax.random.PRNGKey(1),
    }


def td3_iteration(st, b, do_actor, pmin=None, gather=None, pmean=None, half=None):
    """One TD3 iteration over the critics this device holds (all of them when unsharded)."""
    key, k = jax.random.split(st["key"])
    a_next = nets.actor_apply(st["actor_t"], b["next_obs"])
    noise = jnp.clip(NOISE * jax.random.normal(k, a_next.shape), -CLIP, CLIP)
    a_next = jnp.clip(a_next + noise, -1.0, 1.0)
    q_next = nets.critics_apply(st["critic_t"], b["next_obs"], a_next).min(axis=0)  # local min
    if pmin is not None:
        q_next = pmin(q_next)
    y = jax.lax.stop_gradient(b["reward"] + GAMMA * (1.0 - b["terminated"]) * q_next)

    def critic_loss(cp):
        return jnp.sum(jnp.mean((nets.critics_apply(cp, b["obs"], b["action"]) - y[None]) ** 2, axis=-1))

    grads = jax.grad(critic_loss)(st["critic"])
    upd, copt = jax.vmap(adam.update)(grads, st["critic_opt"], st["critic"])
    st = dict(st, key=key, critic=optax.apply_updates(st["critic"], upd), critic_opt=copt)
    if do_actor:
        q1 = nets.index(st["critic"], 0) if gather is None else gather(st["critic"])
        obs = b["obs"] if half is None else half(b["obs"])

        def actor_loss(ap):
            return -jnp.mean(nets.critic_apply(q1, obs, nets.actor_apply(ap, obs)))

        g = jax.grad(actor_loss)(st["actor"])
        if pmean is not None:
            g = pmean(g)
        upd, aopt = adam.update(g, st["actor_opt"], st["actor"])
        st = dict(st, actor=optax.apply_updates(st["actor"], upd), actor_opt=aopt)
        st["critic_t"] = nets.soft_update(st["critic_t"], st["critic"], TAU)
        st["actor_t"] = nets.soft_update(st["actor_t"], st["actor"], TAU)
    return st


def split_iteration(mesh, state_specs, do_actor):
    def body(st, b):
        i = jax.lax.axis_index("c")
        n = b["obs"].shape[0] // 2
        return td3_iteration(
            st,
            b,
            do_actor,
            pmin=lambda q: jax.lax.pmin(q, "c"),
            gather=lambda c: nets.index(jax.lax.all_gather(nets.index(c, 0), "c"), 0),
            pmean=lambda g: jax.lax.pmean(g, "c"),
            half=lambda x: jax.lax.dynamic_slice_in_dim(x, i * n, n, axis=0),
        )

    return jax.shard_map(body, mesh=mesh, in_specs=(state_specs, P()), out_specs=state_specs, check_vma=False)


def time_calls(fns, state, batch, calls):
    t0 = time.perf_counter()
    for c in range(calls):
        state = fns[c % 2](state, batch)
        jax.block_until_ready(state["key"])
    return state, (time.perf_counter() - t0) / calls * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--obs-dim", type=int, default=17)
    ap.add_argument("--act-dim", type=int, default=6)
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="critic_split", help="results name under benchmarks/results/")
    args = ap.parse_args()
    devices = jax.devices("cpu")
    if len(devices) < 2:
        raise SystemExit("needs 2 host devices")
    mesh = Mesh(np.array(devices[:2]), ("c",))
    rng = np.random.default_rng(0)
    b = 256
    batch = {
        "obs": rng.normal(size=(b, args.obs_dim)),
        "action": rng.uniform(-1, 1, (b, args.act_dim)),
        "reward": rng.normal(size=b),
        "next_obs": rng.normal(size=(b, args.obs_dim)),
        "terminated": np.zeros(b),
    }
    batch = {k: jnp.asarray(v, jnp.float32) for k, v in batch.items()}

    state = init(jax.random.PRNGKey(0), args.obs_dim, args.act_dim)
    # critic trees (their Adam states too, step counts included: vmapped init) are split on their leading
    # critic axis; everything else is replicated
    specs = {k: jax.tree.map(lambda _: P("c") if k.startswith("critic") else P(), v) for k, v in state.items()}
    single = [jax.jit(partial(td3_iteration, do_actor=a), donate_argnums=0) for a in (False, True)]
    split = [jax.jit(split_iteration(mesh, specs, a), donate_argnums=0) for a in (False, True)]

    def place(st, sharded):
        if not sharded:
            return jax.device_put(st, devices[0])
        return jax.device_put(st, jax.tree.map(lambda s: NamedSharding(mesh, s), specs))

    # same numbers? one critic-only and one actor iteration each, from the same state
    s1 = place(state, False)
    s2 = place(init(jax.random.PRNGKey(0), args.obs_dim, args.act_dim), True)  # own buffers: s1's get donated
    for c in range(2):
        s1, s2 = single[c](s1, batch), split[c](s2, batch)
    gap = max(
        float(np.max(np.abs(np.asarray(x) - np.asarray(y)))) for x, y in zip(jax.tree.leaves(s1), jax.tree.leaves(s2))
    )
    print(f"max |single - split| after 2 iterations: {gap:.2e}")

    results = {"single": [], "split": []}
    states = {"single": s1, "split": s2}
    fns = {"single": single, "split": split}
    for name in results:  # warm-up
        states[name], _ = time_calls(fns[name], states[name], batch, 50)
    for r in range(args.repeats):
        for name in results:
            states[name], ms = time_calls(fns[name], states[name], batch, args.calls)
            results[name].append(ms)
        print(f"round {r}: " + ", ".join(f"{n} {v[-1]:.3f} ms" for n, v in results.items()), flush=True)
    summary = {n: {"median_ms": statistics.median(v), "runs_ms": v} for n, v in results.items()}
    summary["speedup"] = summary["single"]["median_ms"] / summary["split"]["median_ms"]
    summary["max_abs_gap_after_2_iterations"] = gap
    print(
        f"single {summary['single']['median_ms']:.3f} ms, split {summary['split']['median_ms']:.3f} ms, "
        f"speedup {summary['speedup']:.2f}x"
    )
    save(args.out, summary)


if __name__ == "__main__":
    main()
