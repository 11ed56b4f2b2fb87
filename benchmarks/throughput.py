"""Learning-phase steps/s of many configurations on HalfCheetah-v5, one run each, from the trainer's own
``timing.csv`` (each window's steps/s excludes evaluation time). A run: 1000 warm-up steps, then ``--learn``
learning steps with a window every ``--window`` steps; the figure is the median over the windows after the
first learning window (which holds the compilation).

    python benchmarks/throughput.py pairs      # TD3 with n = 2, 3, 4 pairs x coop none, I, II
    python benchmarks/throughput.py methods    # every method alone and with --coop II
"""

from __future__ import annotations

import argparse
import statistics

from common import save, trained_sps

from coopac import methods


def run_sps(algo: str, coop: str, pairs: int | None, learn: int, window: int) -> dict:
    learning = trained_sps(algo, coop, warmup=1000, learn=learn, window=window, pairs=pairs)
    return {"median": statistics.median(learning), "windows": learning}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("which", choices=("pairs", "methods"))
    parser.add_argument("--learn", type=int, default=2000)
    parser.add_argument("--window", type=int, default=400)
    parser.add_argument("--algos", default=",".join(methods.ALGOS), help="methods: which ones (comma-separated)")
    args = parser.parse_args()
    results = {}
    if args.which == "pairs":
        for n in (2, 3, 4):
            for coop in ("none", "I", "II"):
                results[f"td3 n={n} coop={coop}"] = r = run_sps("td3", coop, n, args.learn, args.window)
                print(f"td3 n={n} coop={coop}: {r['median']:.1f} steps/s", flush=True)
    else:
        for algo in args.algos.split(","):
            for coop in ("none", "II"):
                results[f"{algo} coop={coop}"] = r = run_sps(algo, coop, None, args.learn, args.window)
                print(f"{algo} coop={coop}: {r['median']:.1f} steps/s", flush=True)
    name = f"throughput_{args.which}" + (
        "" if args.which == "pairs" or args.algos == ",".join(methods.ALGOS) else f"_{args.algos.replace(',', '_')}"
    )
    print("saved", save(name, {"learn": args.learn, "window": args.window, "results": results}))


if __name__ == "__main__":
    main()
