"""What the framework costs over its base method: the fused update+act step of every method x variant.

    python benchmarks/coop_cost.py                        # all ten methods, HalfCheetah-v5 sizes, 3 rounds
    python benchmarks/coop_cost.py --algos td3,darc --rounds 5 --calls 200

Variants per method: ``alone`` (``--coop none``, the method's own layout), ``wrapped`` (``--coop none`` with
the framework's n pairs), ``I``, ``II`` (``--value-net skip``, the default) and ``II-train`` (``--value-net
train``). For each it reports

* FLOPs of one call by XLA's cost analysis, averaged over the method's delay schedule (deterministic, free
  of the machine's noise). XLA counts a while loop's body once, so for pair-by-pair methods (a ``lax.scan``
  over the pairs) this is one pair step plus the per-iteration work outside the loop (Implementation II's
  value step): their FLOP ratios over-weight that outside work, and the times are the measure;
* the mean time of ``--calls`` calls on the schedule, after ``--skip`` warm-up calls. Every round times all
  variants of a method back to back, in one process, so the machine's drift hits them alike; the figure is
  the median over ``--rounds`` rounds, and each ratio (II / I, I / wrapped, II-train / I) is the median of
  the per-round ratios.

The issue's goals: II <= 1.1x I, I <= 1.25x wrapped, II-train <= 1.5x I. The minibatch is random replay rows
of the right shape: a step's cost does not depend on its values.
"""

from __future__ import annotations

import argparse
import statistics

import jax
import numpy as np
from common import runner, save, time_steps

from coopac import methods
from coopac.methods.constants import resolve_method

VARIANTS = {  # name -> (coop, pairs from wrapped_pairs?, value_net)
    "alone": ("none", False, "skip"),
    "wrapped": ("none", True, "skip"),
    "I": ("I", False, "skip"),
    "II": ("II", False, "skip"),
    "II-train": ("II", False, "train"),
}
RATIOS = {"II / I": ("II", "I"), "I / wrapped": ("I", "wrapped"), "II-train / I": ("II-train", "I")}
GOALS = {"II / I": 1.1, "I / wrapped": 1.25, "II-train / I": 1.5}


class Variant:
    """One compiled method x variant, ready to be timed on its own schedule."""

    def __init__(self, algo: str, variant: str, obs_dim: int = 17, act_dim: int = 6):
        coop, wrapped, value_net = VARIANTS[variant]
        pairs = resolve_method(methods.get(algo), "HalfCheetah-v5")[0].wrapped_pairs if wrapped else None
        self.runner = runner(
            algo, coop, obs_dim=obs_dim, act_dim=act_dim, pairs=pairs, value_net=value_net, seed_batching="loop"
        )
        self.learner = self.runner.learner
        cfg = self.learner.cfg
        self.state = self.learner.init(jax.random.PRNGKey(0))
        rng = np.random.default_rng(0)
        self.rows = rng.normal(size=(1, self.learner.n_batches, cfg.batch_size, self.learner.layout.width))
        self.rows = self.rows.astype(np.float32)
        self.learner.layout.unpack(self.rows)["terminated"][:] = 0.0
        self.obs = rng.normal(size=(1, obs_dim)).astype(np.float32)
        self.it = 0
        schedule = [self.learner.schedule(i) for i in range(1, 13)]
        flops = {}
        for flags in set(schedule):
            fn = self.runner.jitted_step(flags)
            cost = fn.lower(self.state, self.rows[0], self.obs[0]).compile().cost_analysis()
            cost = cost[0] if isinstance(cost, list) else cost
            flops[flags] = float(cost.get("flops", 0.0))
        self.flops = statistics.mean(flops[f] for f in schedule)

    def time_calls(self, calls: int, skip: int) -> float:
        """Mean seconds per fused call over ``calls`` calls after ``skip`` warm-up calls."""
        self.state, _, total = time_steps(self.runner, self.state, self.rows[0], self.obs[0], self.it + 1, calls, skip)
        self.it += skip + calls
        return statistics.fmean(total)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algos", default=",".join(methods.ALGOS))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=100, help="timed calls per variant per round")
    ap.add_argument("--skip", type=int, default=10)
    ap.add_argument("--name", default="coop_cost")
    args = ap.parse_args()
    results = {}
    for algo in args.algos.split(","):
        variants = {v: Variant(algo, v) for v in VARIANTS}
        rounds = []
        for _ in range(args.rounds):
            rounds.append({v: var.time_calls(args.calls, args.skip) for v, var in variants.items()})
        ms = {v: 1e3 * statistics.median(r[v] for r in rounds) for v in VARIANTS}
        ratios = {k: statistics.median(r[a] / r[b] for r in rounds) for k, (a, b) in RATIOS.items()}
        flops = {v: var.flops for v, var in variants.items()}
        flop_ratios = {k: flops[a] / flops[b] for k, (a, b) in RATIOS.items()}
        results[algo] = {
            "ms_per_call": ms,
            "ratios": ratios,
            "gflop_per_call": {v: f / 1e9 for v, f in flops.items()},
            "flop_ratios": flop_ratios,
            "rounds_s": rounds,
        }
        print(
            f"{algo}: "
            + ", ".join(f"{v} {ms[v]:.2f} ms" for v in VARIANTS)
            + " | "
            + ", ".join(f"{k} {ratios[k]:.2f}x (FLOPs {flop_ratios[k]:.2f}x, goal {GOALS[k]})" for k in RATIOS),
            flush=True,
        )
        path = save(
            args.name, {"rounds": args.rounds, "calls": args.calls, "skip": args.skip, "results": results}
        )  # after every method: a stopped run keeps what it measured
    print("saved", path)


if __name__ == "__main__":
    main()
