"""On this machine, is a sweep faster as one 2-thread job at a time or as two 1-thread jobs side by side?

Runs the same two TD3 HalfCheetah-v5 jobs (1000 warm-up + 1500 learning steps each) both ways through
``coopac sweep`` and reports the wall time of the whole grid, median of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/common.py
from common import save


def grid_seconds(workers: int, threads: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "coopac",
            "sweep",
            "--envs",
            "HalfCheetah-v5",
            "--algos",
            "td3",
            "--coop",
            "none,I",
            "--seeds",
            "0",
            "--steps",
            "2500",
            "--warmup",
            "1000",
            "--eval-every",
            "2500",
            "--eval-episodes",
            "1",
            "--checkpoint-every",
            "0",
            "--out",
            out,
            "--no-progress",
            "--workers",
            str(workers),
            "--threads",
            str(threads),
        ]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    res = {}
    for workers, threads in ((1, 2), (2, 1)):
        times = [grid_seconds(workers, threads) for _ in range(args.repeats)]
        res[f"{workers} workers x {threads} threads"] = {"median_s": statistics.median(times), "all": times}
        print(workers, threads, res[f"{workers} workers x {threads} threads"], flush=True)
    print("saved", save("sweep_threads", res))


if __name__ == "__main__":
    main()
