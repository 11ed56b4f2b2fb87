"""Per-seed numbers of the collected MuJoCo campaigns, beside the published reference where there is one.

    python benchmarks/mujoco_summary.py td3-paper-100k     # TD3 paper settings vs the TD3 paper's curves
    python benchmarks/mujoco_summary.py coop-td3-100k

For every (env, method) cell: each seed's mean evaluation return over [0.9 T, T] (inclusive, as the TD3
paper's reference is computed; coopac's own final return, ``done.json``, uses (0.9 T, T]) and its evaluation
at T, then their mean and the std over seeds. Reads benchmarks/results/mujoco/<campaign>/ only.
"""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "mujoco")
REFERENCE = {("td3-paper-100k", "HalfCheetah-v5", "td3"): {"window": (5403.0, 471.0), "at_T": (5514.0, 584.0)}}


def cells(campaign: str) -> dict:
    out: dict = {}
    base = os.path.join(ROOT, campaign)
    for env in sorted(os.listdir(base)):
        for method in sorted(os.listdir(os.path.join(base, env))):
            for seed in sorted(os.listdir(os.path.join(base, env, method))):
                d = os.path.join(base, env, method, seed)
                if not os.path.exists(os.path.join(d, "done.json")):
                    continue
                steps = json.load(open(os.path.join(d, "config.json")))["config"]["steps"]
                rows = list(csv.DictReader(open(os.path.join(d, "metrics.csv"))))
                evals = {int(r["step"]): float(r["return_mean"]) for r in rows}
                window = [v for s, v in evals.items() if s >= 0.9 * steps]
                out.setdefault((env, method), []).append((seed, float(np.mean(window)), evals[steps]))
    return out


def main() -> int:
    campaign = sys.argv[1] if len(sys.argv) > 1 else "td3-paper-100k"
    for (env, method), seeds in cells(campaign).items():
        window = np.array([w for _, w, _ in seeds])
        last = np.array([x for _, _, x in seeds])
        print(f"{env} {method}: {len(seeds)} seeds")
        for seed, w, x in seeds:
            print(f"  {seed}: mean of evaluations in [90%, 100%] {w:.1f}, evaluation at the end {x:.1f}")
        print(
            f"  mean (std over seeds): window {window.mean():.1f} ({window.std(ddof=1) if len(seeds) > 1 else 0:.1f}), "
            f"at the end {last.mean():.1f} ({last.std(ddof=1) if len(seeds) > 1 else 0:.1f})"
        )
        ref = REFERENCE.get((campaign, env, method))
        if ref:
            print(
                f"  reference: window {ref['window'][0]:.0f} ({ref['window'][1]:.0f}), at the end "
                f"{ref['at_T'][0]:.0f} ({ref['at_T'][1]:.0f})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
