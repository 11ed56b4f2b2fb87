"""The protocol's 5 seeds: one process (loop or vmap) against one seed alone and against two one-thread
processes side by side (what a user of the peers would do on a 2-core machine).

    python benchmarks/seeds_scaling.py [--algo td3] [--coop none] [--rounds 3] [--learn 1200]

Per round, in this order: one seed alone; 5 seeds in one process with ``--seed-batching loop``; the same with
``vmap`` and with ``threads``; and 5 seeds as one-thread processes, two at a time (``coopac sweep
--split-seeds --workers 2 --threads 1``). Each figure is aggregate environment steps per second over the
learning phase (the trainer's timing.csv, first learning window dropped; for the processes, total learning
steps over the wall time of the sweep's learning phases). The issue's goals: 5 seeds in one process >= 1.8x
one seed's steps/s, and >= 1.3x the two-process sweep.

``--compute-only`` times the compiled update alone (random replay rows, no env), ms per call for 5 seeds: one
seed's step five times in a row, the same from two threads at once (two independent computations on the two
cores: the machine's parallel ceiling for this program), the five dispatched back to back (``loop``), and one
vmapped call (``vmap``). Medians of ``--rounds`` x 30 calls, interleaved. It also prints the FLOP rate
each reaches (XLA's count of one call) beside the machine's matmul rates (``common.matmul_gflops``): how much
of the CPU one seed already uses, so how much any way of batching seeds could add.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile

from common import learning_sps, matmul_gflops, save, trained_sps
from common import runner as make_runner

ENV = "HalfCheetah-v5"
WARMUP = 1000


def one_process(algo: str, coop: str, seeds: list[int], learn: int, window: int, batching: str) -> float:
    windows = trained_sps(
        algo, coop, warmup=WARMUP, learn=learn, window=window, env=ENV, seeds=seeds, seed_batching=batching
    )
    return statistics.median(windows) * len(seeds)


def two_processes(algo: str, coop: str, learn: int, window: int) -> float:
    """Aggregate learning steps/s of 5 one-thread single-seed processes run two at a time."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "coopac",
            "sweep",
            "--envs",
            ENV,
            "--algos",
            algo,
            "--coop",
            coop,
            "--seeds",
            "0-4",
            "--split-seeds",
            "--workers",
            "2",
            "--threads",
            "1",
            "--steps",
            str(WARMUP + learn),
            "--warmup",
            str(WARMUP),
            "--eval-every",
            str(window),
            "--eval-episodes",
            "1",
            "--checkpoint-every",
            "0",
            "--out",
            out,
            "--no-progress",
        ]
        subprocess.run(cmd, check=True, capture_output=True)
        label = algo if coop == "none" else f"{algo}-{coop}"
        # each job's learning-phase rate, summed over the two that run at a time: 2 x the median job rate
        rates = []
        for seed in range(5):
            rates.append(statistics.median(learning_sps(os.path.join(out, ENV, label, f"seed{seed}"), WARMUP, window)))
    return 2 * statistics.median(rates)


def compute_only(algo: str, coop: str, rounds: int, calls: int = 30, seeds: int = 5) -> dict:
    import time
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    learners = {batching: make_runner(algo, coop, env=ENV, seed_batching=batching) for batching in ("loop", "vmap")}
    loop, vmap = learners["loop"], learners["vmap"]
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(seeds, loop.learner.n_batches, 256, loop.learner.layout.width)).astype(np.float32)
    obs = rng.normal(size=(seeds, 17)).astype(np.float32)
    step_l, step_v = loop.jitted_step((True, True)), vmap.jitted_step((True, True))
    state = {"loop": loop.init(range(seeds)), "vmap": vmap.init(range(seeds))}
    pool = ThreadPoolExecutor(2)

    def one(s, st):
        out = step_l(st, rows[s], obs[s])
        np.asarray(out[1])
        return out[0]

    def in_a_row(states):
        return [one(s, st) for s, st in enumerate(states)]

    def two_threads(states):
        return list(pool.map(one, range(seeds), states))

    def loop_dispatch(states):
        outs = [step_l(st, rows[s], obs[s]) for s, st in enumerate(states)]
        [np.asarray(o[1]) for o in outs]
        return [o[0] for o in outs]

    def vmapped(states):
        out = step_v(states, rows, obs)
        np.asarray(out[1])
        return out[0]

    variants = {
        "5 x one seed, in a row": ("loop", in_a_row),
        "5 x one seed, two threads": ("loop", two_threads),
        "5 seeds loop": ("loop", loop_dispatch),
        "5 seeds vmap": ("vmap", vmapped),
    }
    times = {k: [] for k in variants}
    for r in range(rounds + 1):  # round 0 compiles and warms up
        for name, (which, fn) in variants.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                state[which] = fn(state[which])
            if r:
                times[name].append((time.perf_counter() - t0) / calls * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    base = med["5 x one seed, in a row"]
    cost = step_l.lower(state["loop"][0], rows[0], obs[0]).compile().cost_analysis()
    flops = float((cost[0] if isinstance(cost, list) else cost).get("flops", 0.0))  # one seed's call
    achieved = {k: seeds * flops / (ms * 1e-3) / 1e9 for k, ms in med.items()}
    ceiling = matmul_gflops()
    for name, ms in med.items():
        print(
            f"compute only, {algo} {coop}: {name}: {ms:.2f} ms per 5 seeds ({base / ms:.2f}x in a row), "
            f"{achieved[name]:.0f} GFLOP/s",
            flush=True,
        )
    print("dense f32 matmul on this machine: " + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in ceiling.items()))
    return {
        "ms": times,
        "median_ms": med,
        "speedup_over_in_a_row": {k: base / v for k, v in med.items()},
        "gflop_per_seed_call": flops / 1e9,
        "achieved_gflops": achieved,
        "matmul_gflops": ceiling,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", default="td3")
    ap.add_argument("--coop", default="none")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--learn", type=int, default=1200)
    ap.add_argument("--window", type=int, default=300)
    ap.add_argument("--compute-only", action="store_true", help="time the compiled update alone (see above)")
    ap.add_argument("--skip-processes", action="store_true", help="leave out the two-process sweep")
    args = ap.parse_args()
    if args.compute_only:
        res = compute_only(args.algo, args.coop, args.rounds)
        print("saved", save(f"seeds_compute_{args.algo}_{args.coop}", dict(res, algo=args.algo, coop=args.coop)))
        return
    variants = {
        "1 seed": lambda: one_process(args.algo, args.coop, [0], args.learn, args.window, "loop"),
        "5 seeds loop": lambda: one_process(
            args.algo, args.coop, [0, 1, 2, 3, 4], args.learn // 2, args.window // 2, "loop"
        ),
        "5 seeds vmap": lambda: one_process(
            args.algo, args.coop, [0, 1, 2, 3, 4], args.learn // 2, args.window // 2, "vmap"
        ),
        "5 seeds threads": lambda: one_process(
            args.algo, args.coop, [0, 1, 2, 3, 4], args.learn // 2, args.window // 2, "threads"
        ),
        "2 x 1-thread processes": lambda: two_processes(args.algo, args.coop, args.learn, args.window),
    }
    if args.skip_processes:
        del variants["2 x 1-thread processes"]
    runs = {k: [] for k in variants}
    for r in range(args.rounds):
        for name, fn in variants.items():
            runs[name].append(fn())
            print(f"round {r + 1}: {name}: {runs[name][-1]:.1f} env steps/s in all", flush=True)
    res = {
        "algo": args.algo,
        "coop": args.coop,
        "learn": args.learn,
        "rounds": args.rounds,
        "runs": runs,
        "median": {k: statistics.median(v) for k, v in runs.items()},
    }
    for best in ("5 seeds loop", "5 seeds vmap", "5 seeds threads"):
        res[f"{best} / 1 seed"] = statistics.median(a / b for a, b in zip(runs[best], runs["1 seed"]))
        print(f"{best}: {res[f'{best} / 1 seed']:.2f}x one seed (goal 1.8)")
        if "2 x 1-thread processes" in runs:
            res[f"{best} / 2 processes"] = statistics.median(
                a / b for a, b in zip(runs[best], runs["2 x 1-thread processes"])
            )
            print(f"{best}: {res[f'{best} / 2 processes']:.2f}x two one-thread processes (goal 1.3)")
    suffix = "_no_processes" if args.skip_processes else ""
    print("saved", save(f"seeds_scaling_{args.algo}_{args.coop}{suffix}", res))


if __name__ == "__main__":
    main()
