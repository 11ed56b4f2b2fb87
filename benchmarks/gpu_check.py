"""The prepared accelerator check (run by ``benchmarks/gpu_check.sh``): device, steps/s, GPU = CPU, a shared sweep.

    python benchmarks/gpu_check.py            # on the accelerator machine
    python benchmarks/gpu_check.py --cpu      # the same checks on the CPU (CI keeps the script working)

1. prints the JAX devices;
2. learning-phase steps/s (trainer's timing.csv, first window dropped) of TD3 and Our DARC (II) on
   HalfCheetah-v5, 1 seed and 5 seeds (``--seeds``) with ``--seed-batching vmap`` (per seed and in all);
3. one update of TD3-II and DARC-II on the default device against the same update on the CPU: every
   parameter equal to 1e-4 (absolute, or relative to the value's size);
4. ``coopac sweep`` of two jobs at once on the same device, neither preallocating the GPU's memory
   (XLA_PYTHON_CLIENT_PREALLOCATE=false), both must finish.
Results go to ``benchmarks/results/gpu_check[_cpu].json`` (or ``$OUT`` when set) and stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ENV = "HalfCheetah-v5"


def steps_per_second(algo: str, coop: str, seeds: list[int], learn: int, window: int) -> dict:
    from common import trained_sps

    # Warm-up of one window, so that the only evaluations (which the steps/s leave out, but which cost a
    # 1000-step episode each) are those that end a window; the first learning window (compilation) is dropped.
    windows = trained_sps(
        algo, coop, warmup=window, learn=learn, window=window, env=ENV, seeds=seeds, seed_batching="vmap"
    )
    sps = statistics.median(windows)
    return {"per_seed": sps, "all_seeds": sps * len(seeds)}


def update_matches_cpu(algo: str, coop: str) -> float:
    """Largest scaled difference between one update on the default device and on the CPU."""
    import jax
    import numpy as np
    from common import learner as make_learner

    learner = make_learner(algo, coop, env=ENV)
    rng = np.random.default_rng(0)
    nb = learner.n_batches
    batch = {
        "obs": rng.normal(size=(nb, 256, 17)),
        "action": rng.uniform(-1, 1, (nb, 256, 6)),
        "reward": rng.normal(size=(nb, 256)),
        "next_obs": rng.normal(size=(nb, 256, 17)),
        "terminated": np.zeros((nb, 256)),
    }
    batch = {k: v.astype(np.float32) for k, v in batch.items()}
    cpu = jax.devices("cpu")[0]
    results = []
    for device in (jax.devices()[0], cpu):
        with jax.default_device(device):
            state = learner.init(jax.random.PRNGKey(0))
            new, _ = jax.jit(lambda st, b: learner.update(st, b, True, True))(state, batch)
            results.append(jax.device_get(new))
    worst = 0.0
    for a, b in zip(jax.tree.leaves(results[0]), jax.tree.leaves(results[1])):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))) if a.size else 0.0)
    return worst


def shared_sweep(out: str, steps: int) -> dict:
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")
    start = time.time()
    cmd = [
        sys.executable,
        "-m",
        "coopac",
        "sweep",
        "--envs",
        ENV,
        "--algos",
        "td3",
        "--coop",
        "none,I",
        "--seeds",
        "0",
        "--steps",
        str(steps),
        "--warmup",
        str(min(1000, steps // 2)),
        "--eval-every",
        str(steps),
        "--eval-episodes",
        "1",
        "--workers",
        "2",
        "--threads",
        "1",
        "--out",
        out,
        "--no-progress",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    done = [os.path.exists(os.path.join(out, ENV, label, "seed0", "done.json")) for label in ("td3", "td3-I")]
    return {
        "rc": proc.returncode,
        "both_done": all(done),
        "seconds": time.time() - start,
        "tail": proc.stdout.strip().splitlines()[-1:] + proc.stderr.strip().splitlines()[-2:],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cpu", action="store_true", help="run everything on the CPU (JAX_PLATFORMS=cpu)")
    ap.add_argument("--learn", type=int, default=1500, help="learning steps per throughput run")
    ap.add_argument("--window", type=int, default=300, help="steps per timing window (--learn: 2 or more)")
    ap.add_argument("--sweep-steps", type=int, default=3000)
    ap.add_argument("--seeds", type=int, default=5, help="seeds of the batched throughput run (the paper's 5)")
    args = ap.parse_args()
    if args.learn < 2 * args.window:
        ap.error(f"--learn ({args.learn}) must be at least two windows (--window {args.window}): the first is dropped")
    if args.cpu:
        os.environ["JAX_PLATFORMS"] = "cpu"
    import jax

    res = {"devices": [str(d) for d in jax.devices()], "backend": jax.default_backend(), "throughput": {}}
    print("devices:", ", ".join(res["devices"]), flush=True)
    for algo, coop in (("td3", "none"), ("darc", "II")):
        for seeds in ([0], list(range(args.seeds))):
            name = f"{algo}-{coop} {len(seeds)} seed(s)"
            res["throughput"][name] = r = steps_per_second(algo, coop, seeds, args.learn, args.window)
            print(f"{name}: {r['per_seed']:.1f} steps/s per seed, {r['all_seeds']:.1f} in all", flush=True)
    res["update_vs_cpu"] = {}
    for algo, coop in (("td3", "II"), ("darc", "II")):
        res["update_vs_cpu"][f"{algo}-{coop}"] = diff = update_matches_cpu(algo, coop)
        print(
            f"one {algo}-{coop} update, {res['backend']} vs cpu: largest scaled difference {diff:.2e} "
            f"({'ok' if diff <= 1e-4 else 'ABOVE 1e-4'})",
            flush=True,
        )
    with tempfile.TemporaryDirectory() as out:
        res["shared_sweep"] = sweep = shared_sweep(out, args.sweep_steps)
    print(
        f"sweep of 2 jobs sharing the device: rc {sweep['rc']}, both done: {sweep['both_done']}, "
        f"{sweep['seconds']:.0f} s",
        flush=True,
    )
    ok = sweep["both_done"] and sweep["rc"] == 0 and all(d <= 1e-4 for d in res["update_vs_cpu"].values())
    res["ok"] = ok
    out_dir = os.environ.get("OUT") or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    path = os.path.join(out_dir, "gpu_check_cpu.json" if args.cpu else "gpu_check.json")
    os.makedirs(out_dir, exist_ok=True)
    with open(path, "w") as f:
        json.dump(dict(res, date=time.strftime("%Y-%m-%d %H:%M")), f, indent=2)
    print(("gpu_check: all checks passed" if ok else "gpu_check: a check FAILED") + f"; saved {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
