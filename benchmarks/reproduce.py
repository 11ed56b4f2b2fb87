"""MuJoCo learning campaigns as data: run one through ``coopac sweep``, then collect its finished runs.

    python benchmarks/reproduce.py list                       # the campaigns and their settings
    python benchmarks/reproduce.py run td3-paper-100k         # into runs/td3-paper-100k/ (resumable)
    python benchmarks/reproduce.py run coop-td3-100k --envs HalfCheetah-v5 --coops none,I --workers 2
    python benchmarks/reproduce.py collect td3-paper-100k     # finished seeds -> benchmarks/results/mujoco/
    coopac report benchmarks/results/mujoco/td3-paper-100k --out report/   # tables and curves from them

``run`` is a sweep with one job per seed (``--split-seeds``): a seed with ``done.json`` is skipped, one with a
checkpoint resumes, so a campaign stopped at any point continues where it stopped. ``collect`` copies, for every
seed that has ``done.json``, just ``config.json``, ``metrics.csv``, ``timing.csv`` and ``done.json`` (no
checkpoints, replay or TensorBoard files) into ``benchmarks/results/mujoco/<campaign>/`` in the run-directory
layout, which is what ``coopac report`` reads. ``run`` collects after every finished job as well.
Never run from CI: a campaign is hours of CPU.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results", "mujoco")
KEPT_FILES = ("config.json", "metrics.csv", "timing.csv", "done.json")

# The paper's protocol (spec 1.3) except for the budget and the evaluation period.
PAPER_PROTOCOL_100K = ["--steps", "100000", "--warmup", "10000", "--eval-every", "5000", "--eval-episodes", "10"]

CAMPAIGNS = {
    "td3-paper-100k": {
        "about": "TD3 with the TD3 paper's settings (400-300 MLPs, batch 100, Adam 1e-3, 10k uniform start "
                 "steps, eval every 5k with 10 episodes, target noise 0.2 clip 0.5, exploration 0.1, policy "
                 "delay 2), 100k steps. Reference (TD3 paper, MuJoCo v1, 10 seeds): mean of each seed's "
                 "evaluations in [90k, 100k] 5403 (std 471); evaluation at 100k 5514 (584).",
        "envs": ["HalfCheetah-v5"], "algos": ["td3"], "coops": ["none"], "seeds": "0-4",
        "flags": PAPER_PROTOCOL_100K + ["--hidden", "400,300", "--batch-size", "100", "--lr-actor", "1e-3",
                                        "--lr-critic", "1e-3", "--target-noise", "0.2", "--noise-clip", "0.5",
                                        "--explore-noise", "0.1", "--actor-delay", "2", "--target-period", "2"],
    },
    "coop-td3-100k": {
        "about": "TD3 vs Our TD3 (I) vs Our TD3 (II), the paper's protocol networks (256-256, batch 256, 10k "
                 "warm-up), eval every 5k steps, 100k steps.",
        "envs": ["HalfCheetah-v5", "Hopper-v5"], "algos": ["td3"], "coops": ["none", "I", "II"], "seeds": "0-4",
        "flags": PAPER_PROTOCOL_100K,
    },
    "coop-darc-100k": {
        "about": "DARC vs Our DARC (I) vs Our DARC (II), settings as coop-td3-100k.",
        "envs": ["HalfCheetah-v5", "Hopper-v5"], "algos": ["darc"], "coops": ["none", "I", "II"],
        "seeds": "0-4", "flags": PAPER_PROTOCOL_100K,
    },
}


def campaign(name: str) -> dict:
    if name not in CAMPAIGNS:
        sys.exit(f"reproduce: unknown campaign {name!r}; choose one of {', '.join(CAMPAIGNS)}")
    return CAMPAIGNS[name]


def collect(name: str, runs_root: str) -> list[str]:
    """Copy the kept files of every finished seed under ``runs_root`` into the results tree; returns the
    seed directories copied (relative paths)."""
    copied = []
    out_root = os.path.join(RESULTS, name)
    for here, dirs, files in os.walk(runs_root):
        dirs[:] = [d for d in dirs if not d.startswith(".") and d not in ("checkpoint", "replay", "tb")]
        if "done.json" not in files:
            continue
        rel = os.path.relpath(here, runs_root)
        dest = os.path.join(out_root, rel)
        os.makedirs(dest, exist_ok=True)
        for fname in KEPT_FILES:
            if fname in files:
                shutil.copy2(os.path.join(here, fname), os.path.join(dest, fname))
        copied.append(rel)
    return sorted(copied)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list")
    for cmd in ("run", "collect"):
        p = sub.add_parser(cmd)
        p.add_argument("campaign")
        p.add_argument("--runs", default=None, help="run root (default runs/<campaign>)")
        if cmd == "run":
            p.add_argument("--envs", default=None, help="a subset of the campaign's envs, comma-separated")
            p.add_argument("--coops", default=None, help="a subset of the campaign's coop variants")
            p.add_argument("--seeds", default=None, help="a subset of the campaign's seeds, e.g. 0-1")
            p.add_argument("--workers", type=int, default=1, help="parallel jobs (default 1: leaves a core free)")
            p.add_argument("--python", default=sys.executable)
    args = ap.parse_args(argv)
    if args.cmd == "list":
        for name, c in CAMPAIGNS.items():
            print(f"{name}: {', '.join(c['envs'])} x {', '.join(c['algos'])} x coop {', '.join(c['coops'])} "
                  f"x seeds {c['seeds']}\n  {c['about']}\n  flags: {' '.join(c['flags'])}")
        return 0
    c = campaign(args.campaign)
    runs = args.runs or os.path.join(ROOT, "runs", args.campaign)
    if args.cmd == "collect":
        for rel in collect(args.campaign, runs):
            print(f"collected {rel}")
        return 0
    envs = args.envs or ",".join(c["envs"])
    coops = args.coops or ",".join(c["coops"])
    cmd = [args.python, "-m", "coopac", "sweep", "--envs", envs, "--algos", ",".join(c["algos"]), "--coop", coops,
           "--seeds", args.seeds or c["seeds"], "--split-seeds", "--workers", str(args.workers), "--threads", "1",
           "--out", runs, "--no-progress", *c["flags"]]
    print("reproduce:", " ".join(cmd), flush=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    for line in proc.stdout:  # collect as each job finishes, so a stop mid-campaign keeps finished seeds
        print(line, end="", flush=True)
        if line.startswith("done "):
            collect(args.campaign, runs)
    code = proc.wait()
    for rel in collect(args.campaign, runs):
        print(f"collected {rel}")
    return code


if __name__ == "__main__":
    sys.exit(main())
