"""Where a training step's time goes: the fused update+act call of one method, without the environment.

    python benchmarks/step_profile.py                       # TD3, HalfCheetah-v5 sizes (obs 17, act 6)
    python benchmarks/step_profile.py --algo darc --coop II
    python benchmarks/step_profile.py --flags=";--xla_cpu_multi_thread_eigen=false"   # compare XLA_FLAGS
    taskset -c 0 python benchmarks/step_profile.py          # on one core (saved with the suffix _cpus1)

For the compiled step it reports
* FLOPs per call from XLA's own cost analysis, for a critic-only iteration and an actor (+ target) iteration;
* dispatch time (the Python call returning) and compute wait (until the action is on the host), medians over
  ``--calls`` calls that follow the method's delay schedule, after ``--skip`` warm-up calls;
* the effective GFLOP/s of the step, beside the rate XLA reaches on a chain of dependent 256x256 matmuls in
  one call (the machine's practical ceiling for these layer sizes: no dispatch, no small ops).

With ``--flags`` (settings separated by ``;``, an empty one = the default) each XLA_FLAGS setting runs in
its own process, ``--repeats`` times, interleaved (so slow drift of the machine hits every setting alike);
the figure per setting is the median of its runs' mean call times. The minibatch is random replay rows of the
right shape: the step's cost does not depend on its values.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from common import matmul_gflops, save, time_steps
from common import runner as make_runner


def measure(algo: str, coop: str, obs_dim: int, act_dim: int, calls: int, skip: int) -> dict:
    import jax
    import numpy as np

    seeds = make_runner(algo, coop, obs_dim=obs_dim, act_dim=act_dim, seeds=[0], seed_batching="loop")
    learner = seeds.learner
    state = learner.init(jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    nb, b = learner.n_batches, learner.cfg.batch_size
    rows = rng.normal(size=(nb, b, learner.layout.width)).astype(np.float32)  # replay rows, as the trainer's
    learner.layout.unpack(rows)["terminated"][:] = 0.0
    obs = rng.normal(size=obs_dim).astype(np.float32)

    flops = {}
    for actor, target in {learner.schedule(i) for i in range(1, 7)}:
        fn = jax.jit(lambda st, r, o, a=actor, t=target: learner.train_step(st, learner.layout.unpack(r), o, a, t))
        cost = fn.lower(state, rows, obs).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        flops[f"actor={actor},target={target}"] = float(cost.get("flops", 0.0))

    state, dispatch, total = time_steps(seeds, state, rows, obs, 1, calls, skip)
    wait = [t - d for d, t in zip(dispatch, total)]
    gflop = [flops["actor={},target={}".format(*learner.schedule(i))] / 1e9 for i in range(skip + 1, skip + calls + 1)]

    ceiling = matmul_gflops()["chained_256"]
    mean_total = statistics.fmean(total)
    return {
        "algo": algo,
        "coop": coop,
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "calls": calls,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "gflop_per_call": flops,
        "dispatch_ms_median": 1e3 * statistics.median(dispatch),
        "wait_ms_median": 1e3 * statistics.median(wait),
        "call_ms_mean": 1e3 * mean_total,
        "effective_gflops": statistics.fmean(gflop) / mean_total,
        "chained_256_matmul_gflops": ceiling,
        "cpus_allowed": len(os.sched_getaffinity(0)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="td3")
    parser.add_argument("--coop", default="none")
    parser.add_argument("--obs-dim", type=int, default=17)
    parser.add_argument("--act-dim", type=int, default=6)
    parser.add_argument("--calls", type=int, default=400)
    parser.add_argument("--skip", type=int, default=40)
    parser.add_argument(
        "--flags",
        default=None,
        help="XLA_FLAGS settings to compare, separated by ';' (write --flags=...); each runs in its own process",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print one JSON line (used by --flags)")
    args = parser.parse_args()
    common = [
        "--algo",
        args.algo,
        "--coop",
        args.coop,
        "--obs-dim",
        str(args.obs_dim),
        "--act-dim",
        str(args.act_dim),
        "--calls",
        str(args.calls),
        "--skip",
        str(args.skip),
    ]
    if args.flags is None:
        res = measure(args.algo, args.coop, args.obs_dim, args.act_dim, args.calls, args.skip)
        if args.json:
            print(json.dumps(res))
            return
        for key, value in res.items():
            print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
        suffix = "" if res["cpus_allowed"] == os.cpu_count() else f"_cpus{res['cpus_allowed']}"
        print("saved", save(f"step_profile_{args.algo}_{args.coop}{suffix}", res))
        return
    runs = {fl.strip(): [] for fl in args.flags.split(";")}
    for _ in range(args.repeats):
        for fl in runs:
            out = subprocess.run(
                [sys.executable, __file__, *common, "--json"],
                capture_output=True,
                text=True,
                env=dict(os.environ, XLA_FLAGS=fl),
                check=True,
            ).stdout
            runs[fl].append(json.loads(out.strip().splitlines()[-1]))
    summary = {}
    for fl, rs in runs.items():
        summary[fl or "(default)"] = {
            "call_ms_median": statistics.median(r["call_ms_mean"] for r in rs),
            "call_ms_runs": [r["call_ms_mean"] for r in rs],
        }
        each = ", ".join(f"{r['call_ms_mean']:.3f}" for r in rs)
        print(
            f"[{fl or 'default'}] {summary[fl or '(default)']['call_ms_median']:.3f} ms per call (runs {each})",
            flush=True,
        )
    print("saved", save(f"step_profile_flags_{args.algo}_{args.coop}", {"repeats": args.repeats, "results": summary}))


if __name__ == "__main__":
    main()
