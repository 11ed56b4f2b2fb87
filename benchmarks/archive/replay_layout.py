"""Replay layout: one row per transition (coopac's buffer) against one array per field, for TD3 at HalfCheetah-v5
sizes. What is timed is what the trainer does per learning step: sample a minibatch, then the fused
update-and-act call until the action is on the host.

    python benchmarks/replay_layout.py [--rounds 10 --calls 200]

* ``rows``: ``ReplayBuffer.sample`` (one gather) and the learner's own compiled step, which unpacks the rows
  inside the call (one host-to-device transfer);
* ``fields``: the same transitions as five contiguous arrays, five gathers, and the same ``train_step``
  compiled to take the five arrays (five transfers).

Both variants run in one process, in alternating order per round (ABBA), so the machine's drift hits both;
the figure is the median over rounds of each variant's mean time per step, and the ratio is per round.
Sampling is also timed alone.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/common.py
from common import save


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--size", type=int, default=200_000, help="transitions in the buffer")
    args = parser.parse_args()

    import jax
    import numpy as np
    from common import runner as make_runner

    from coopac.buffer import ReplayBuffer

    obs_dim, act_dim = 17, 6
    seeds = make_runner("td3", seeds=[0], seed_batching="loop")
    learner = seeds.learner
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(args.size, obs_dim, act_dim)
    buf.rows[:] = rng.normal(size=buf.rows.shape).astype(np.float32)
    buf.data["terminated"][:] = 0.0
    buf.size = args.size
    fields = {k: np.ascontiguousarray(v) for k, v in buf.data.items()}
    nb, b = learner.n_batches, learner.cfg.batch_size
    obs = rng.normal(size=obs_dim).astype(np.float32)
    flag_sets = sorted({learner.schedule(i) for i in range(1, 7)})
    field_steps = {
        f: jax.jit(lambda st, bt, o, f=f: learner.train_step(st, bt, o, f[0], f[1]), donate_argnums=0)
        for f in flag_sets
    }

    def sample_fields(r):
        idx = r.integers(0, args.size, size=(nb, b))
        return {k: v[idx] for k, v in fields.items()}

    def run(variant, state, calls, start):
        t0 = time.perf_counter()
        for i in range(start, start + calls):
            flags = learner.schedule(i)
            if variant == "rows":
                state, action, _ = seeds.step_fn(flags)(state, buf.sample(rng, nb, b), obs)
            else:
                state, action, _ = field_steps[flags](state, sample_fields(rng), obs)
            np.asarray(action)
        return state, (time.perf_counter() - t0) / calls * 1e3

    states = {v: learner.init(jax.random.PRNGKey(0)) for v in ("rows", "fields")}
    for v in states:  # compile and warm up
        states[v], _ = run(v, states[v], 20, 1)
    ms = {v: [] for v in states}
    for r in range(args.rounds):
        order = ("rows", "fields") if r % 2 == 0 else ("fields", "rows")
        for v in order:
            states[v], t = run(v, states[v], args.calls, 21 + r * args.calls)
            ms[v].append(t)
    ratios = [f / r for f, r in zip(ms["fields"], ms["rows"])]

    def sample_us(fn):
        t0 = time.perf_counter()
        for _ in range(2000):
            fn()
        return (time.perf_counter() - t0) / 2000 * 1e6

    res = {
        "size": args.size,
        "rounds": args.rounds,
        "calls": args.calls,
        "width": buf.layout.width,
        "ms_per_step_rows": statistics.median(ms["rows"]),
        "ms_per_step_fields": statistics.median(ms["fields"]),
        "runs_rows": ms["rows"],
        "runs_fields": ms["fields"],
        "fields_over_rows_per_round": ratios,
        "fields_over_rows": statistics.median(ratios),
        "sample_us_rows": sample_us(lambda: buf.sample(rng, nb, b)),
        "sample_us_fields": sample_us(lambda: sample_fields(rng)),
    }
    for key, value in res.items():
        print(f"{key}: {[round(x, 3) for x in value] if isinstance(value, list) else value}")
    print("saved", save("replay_layout", res))


if __name__ == "__main__":
    main()
