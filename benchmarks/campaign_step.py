"""A campaign's step under the campaign's own condition: two one-thread training jobs side by side.

    python benchmarks/campaign_step.py [--configs sw,sw-II,td3,darc] [--variants unbound,bound,pinned] [--learn 3000]
                                       [--repeats 2]

The campaigns run as two one-thread jobs (``coopac sweep``'s default on this 2-core CPU), so that is what is
measured: for each configuration, two ``benchmarks/trainer_overhead.py`` runs (HalfCheetah-v5, seeds 0 and
1, ``coopac.sweep.thread_env(1)``) start together; each reports its learning-phase steps/s (``timing.csv``,
evaluation excluded, first learning window dropped) and where an environment step's time goes (means of
per-step timers, so the parts add up: the fused update-and-act call, the env step, replay sample and
store, the rest of the loop; the evaluation's time spread over the window's steps). Configurations and
variants are interleaved,
``--repeats`` times. A variant is how the two jobs run: ``unbound`` free to run on both cores (``coopac
sweep --pin off``), ``bound`` each job's threads bound to a core of its own once JAX's CPU client exists
(``COOPAC_CPUS``, what ``coopac sweep`` does by default: the numbers stay an unbound run's), ``pinned`` each
job on its own core from its start (``os.sched_setaffinity`` before exec: XLA then sizes its thread pool to
one and partitions its loops differently, so the numbers differ in the last bits), and ``flag=VALUE`` (or
e.g. ``bound+flag=VALUE``) with ``--xla_cpu_<flag>=VALUE`` added to ``XLA_FLAGS``.

Against that, in the same run: XLA's FLOP count of the compiled step (averaged over the method's delay
schedule, with the pair-by-pair methods' ``lax.scan`` unrolled so that every pair counts), and the one-core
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


def thread_env(variant: str = "unbound", core: int = 0) -> dict:
    from coopac.sweep import thread_env

    env = thread_env(1)
    env.pop("COOPAC_CPUS", None)
    for part in variant.split("+"):
        if "=" in part:
            env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + f" --xla_cpu_{part}"
        elif part == "bound":
            env["COOPAC_CPUS"] = str(core % os.cpu_count())
    return env


def pin(variant: str, core: int):
    """A ``preexec_fn`` binding the child to ``core`` for the pinned variants (None otherwise)."""
    if "pinned" not in variant.split("+"):
        return None
    return lambda: os.sched_setaffinity(0, {core % os.cpu_count()})


def step_gflop(algo: str, coop: str) -> float:
    """XLA's FLOPs of one step, averaged over the delay schedule. XLA counts a loop's body once, so the step
    is compiled for counting with every ``lax.scan`` unrolled (the pair-by-pair loop of the wrapped methods)."""
    import functools

    import jax
    import numpy as np

    seeds = runner(algo, coop, seed_batching="loop")
    lrn = seeds.learner
    state = lrn.init(jax.random.PRNGKey(0))
    rows = np.zeros((lrn.n_batches, lrn.cfg.batch_size, lrn.layout.width), np.float32)
    obs = np.zeros(17, np.float32)
    flops = {}
    schedule = [lrn.schedule(i) for i in range(1, 13)]
    scan = jax.lax.scan
    jax.lax.scan = functools.partial(scan, unroll=True)
    try:
        costs = {f: seeds.jitted_step(f).lower(state, rows, obs).compile().cost_analysis() for f in set(schedule)}
    finally:
        jax.lax.scan = scan
    for flags, cost in costs.items():
        cost = cost[0] if isinstance(cost, list) else cost
        flops[flags] = float(cost.get("flops", 0.0))
    return statistics.fmean(flops[f] for f in schedule) / 1e9


MATMUL = (
    "import sys; sys.path.insert(0, {here!r}); from common import matmul_gflops; print(matmul_gflops()['chained_256'])"
)


def one_core_rate(side_by_side: int, variant: str = "unbound") -> list[float]:
    """The chained-matmul rate of ``side_by_side`` one-thread processes started together."""
    cmd = [sys.executable, "-c", MATMUL.format(here=HERE)]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=thread_env(variant), preexec_fn=pin(variant, k))
        for k in range(side_by_side)
    ]
    return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def two_jobs(algo: str, coop: str, learn: int, window: int, variant: str) -> list[dict]:
    procs = []
    for seed in (0, 1):
        cmd = [sys.executable, os.path.join(HERE, "trainer_overhead.py"), "--algo", algo, "--coop", coop]
        cmd += ["--learn", str(learn), "--window", str(window), "--calls", "0", "--seed", str(seed), "--json"]
        env, pre = thread_env(variant, seed), pin(variant, seed)
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env, preexec_fn=pre))
    return [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def summary(jobs: list[dict], gflop: float, rate: float) -> dict:
    keys = ("step_seeds", "env_step", "sample", "add")
    med = {k: statistics.median(j[f"{k}_ms_mean"] for j in jobs) for k in keys}
    ms = statistics.median(j["ms_per_env_step"] for j in jobs)
    sps = statistics.median(j["steps_per_s"] for j in jobs)
    bound = rate / gflop
    return {
        "steps_per_s_per_job": sps,
        "jobs_steps_per_s": [j["steps_per_s"] for j in jobs],
        "gflop_per_step": gflop,
        "bound_steps_per_s": bound,
        "ratio_to_bound": sps / bound,
        "ms": {
            "step": ms,
            "update_and_act_call": med["step_seeds"],
            "env_step": med["env_step"],
            "replay_sample": med["sample"],
            "replay_store": med["add"],
            "rest_of_loop": ms - sum(med.values()),
            "evaluation_per_step": statistics.median(j["eval_ms_per_env_step"] for j in jobs),
        },
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--variants", default="unbound,bound")
    ap.add_argument("--learn", type=int, default=3000)
    ap.add_argument("--window", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--name", default="campaign_step", help="results file name (benchmarks/results/NAME.json)")
    args = ap.parse_args()
    names, variants = args.configs.split(","), args.variants.split(",")
    rates = {"alone": one_core_rate(1), "two_side_by_side": one_core_rate(2)}
    rates["two_side_by_side_pinned"] = one_core_rate(2, "pinned")
    # the bound: one core's rate while the other core is busy too, the better of free and pinned processes
    rate = max(statistics.median(rates["two_side_by_side"]), statistics.median(rates["two_side_by_side_pinned"]))
    gflop = {n: step_gflop(*CONFIGS[n]) for n in names}
    jobs: dict = {(n, v): [] for n in names for v in variants}
    for _ in range(args.repeats):
        for n in names:
            for v in variants:
                jobs[n, v] += two_jobs(*CONFIGS[n], args.learn, args.window, v)
    table: dict = {}
    for n in names:
        for v in variants:
            t = table.setdefault(n, {})[v] = summary(jobs[n, v], gflop[n], rate)
            parts = ", ".join(f"{k} {x:.2f}" for k, x in t["ms"].items())
            print(
                f"{n} [{v}]: {t['steps_per_s_per_job']:.1f} steps/s per job "
                f"(jobs {', '.join(f'{x:.1f}' for x in t['jobs_steps_per_s'])}); {gflop[n]:.3f} GFLOP/step; "
                f"bound {t['bound_steps_per_s']:.0f} steps/s at {rate:.1f} GFLOP/s; "
                f"{100 * t['ratio_to_bound']:.0f}% of it | ms: {parts}",
                flush=True,
            )
    out = {"learn": args.learn, "window": args.window, "repeats": args.repeats, "variants": variants}
    print("saved", save(args.name, dict(out, matmul_gflops=rates, bound_gflops=rate, configs=table)))


if __name__ == "__main__":
    main()
