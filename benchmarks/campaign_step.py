"""A campaign's step under the campaign's own condition: two one-thread training jobs side by side.

    python benchmarks/campaign_step.py [--configs sw,sw-II,td3,darc] [--learn 3000] [--repeats 2]

The campaigns run as two one-thread jobs (``coopac sweep``'s default on this 2-core CPU), so that is what is
measured: for each configuration, two ``benchmarks/trainer_overhead.py`` runs (HalfCheetah-v5, seeds 0 and
1, ``coopac.sweep.thread_env(1)``) start together; each reports its learning-phase steps/s (``timing.csv``,
evaluation excluded, first learning window dropped) and where an environment step's time goes (medians of
per-step timers: the fused update-and-act call, the env step, replay sample and store, the rest of the loop;
the evaluation's time spread over the window's steps). Configurations are interleaved, ``--repeats`` times.

Against that, in the same run: XLA's FLOP count of the compiled step (averaged over the method's delay
schedule; for pair-by-pair methods the while loop's body counts once, see ``coop_cost.py``), and the one-core
matmul rate (``common.matmul_gflops``'s chain of 256 x 256 matmuls in a one-thread process), alone and with a
second such process beside it. The bound is that rate over the step's FLOPs; the ratio is steps/s over the
bound. Pause background work while it runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from common import runner, save

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIGS = {"sw": ("sw", "none"), "sw-II": ("sw", "II"), "td3": ("td3", "none"), "darc": ("darc", "none")}


def thread_env() -> dict:
    from coopac.sweep import thread_env

    return thread_env(1)


def step_gflop(algo: str, coop: str) -> float:
    import jax
    import numpy as np

    seeds = runner(algo, coop, seed_batching="loop")
    lrn = seeds.learner
    state = lrn.init(jax.random.PRNGKey(0))
    rows = np.zeros((lrn.n_batches, lrn.cfg.batch_size, lrn.layout.width), np.float32)
    obs = np.zeros(17, np.float32)
    flops = {}
    schedule = [lrn.schedule(i) for i in range(1, 13)]
    for flags in set(schedule):
        cost = seeds.jitted_step(flags).lower(state, rows, obs).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        flops[flags] = float(cost.get("flops", 0.0))
    return statistics.fmean(flops[f] for f in schedule) / 1e9


MATMUL = (
    "import sys; sys.path.insert(0, {here!r}); from common import matmul_gflops; print(matmul_gflops()['chained_256'])"
)


def one_core_rate(side_by_side: int) -> list[float]:
    """The chained-matmul rate of ``side_by_side`` one-thread processes started together."""
    cmd = [sys.executable, "-c", MATMUL.format(here=HERE)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=thread_env()) for _ in range(side_by_side)]
    return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def two_jobs(algo: str, coop: str, learn: int, window: int) -> list[dict]:
    procs = []
    for seed in (0, 1):
        cmd = [sys.executable, os.path.join(HERE, "trainer_overhead.py"), "--algo", algo, "--coop", coop]
        cmd += ["--learn", str(learn), "--window", str(window), "--calls", "0", "--seed", str(seed), "--json"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=thread_env()))
    return [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--learn", type=int, default=3000)
    ap.add_argument("--window", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    names = args.configs.split(",")
    rates = {"alone": one_core_rate(1), "two_side_by_side": one_core_rate(2)}
    rate = statistics.median(rates["two_side_by_side"])  # GFLOP/s of one core while the other is busy too
    gflop = {n: step_gflop(*CONFIGS[n]) for n in names}
    jobs: dict = {n: [] for n in names}
    for _ in range(args.repeats):
        for n in names:
            jobs[n] += two_jobs(*CONFIGS[n], args.learn, args.window)
    keys = ("step_seeds", "env_step", "sample", "add")
    table = {}
    for n in names:
        med = {k: statistics.median(j[f"{k}_ms_median"] for j in jobs[n]) for k in keys}
        ms = statistics.median(j["ms_per_env_step"] for j in jobs[n])
        sps = statistics.median(j["steps_per_s"] for j in jobs[n])
        bound = rate / gflop[n]
        table[n] = {
            "steps_per_s_per_job": sps,
            "jobs_steps_per_s": [j["steps_per_s"] for j in jobs[n]],
            "gflop_per_step": gflop[n],
            "bound_steps_per_s": bound,
            "ratio_to_bound": sps / bound,
            "ms": {
                "step": ms,
                "update_and_act_call": med["step_seeds"],
                "env_step": med["env_step"],
                "replay_sample": med["sample"],
                "replay_store": med["add"],
                "rest_of_loop": ms - sum(med.values()),
                "evaluation_per_step": statistics.median(j["eval_ms_per_env_step"] for j in jobs[n]),
            },
        }
        t = table[n]
        parts = ", ".join(f"{k} {v:.2f}" for k, v in t["ms"].items())
        print(
            f"{n}: {sps:.1f} steps/s per job (jobs {', '.join(f'{x:.1f}' for x in t['jobs_steps_per_s'])}); "
            f"{gflop[n]:.3f} GFLOP/step; bound {bound:.0f} steps/s at {rate:.1f} GFLOP/s; "
            f"{100 * t['ratio_to_bound']:.0f}% of it | ms: {parts}",
            flush=True,
        )
    out = {"learn": args.learn, "window": args.window, "repeats": args.repeats, "matmul_gflops": rates}
    print("saved", save("campaign_step", dict(out, configs=table)))


if __name__ == "__main__":
    main()
