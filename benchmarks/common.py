"""Shared helpers of the benchmark scripts: differential timing of learning-phase steps/s.

Learning-phase steps/s is measured as (N2 - N1) / (T2 - T1) for two fresh runs of the same configuration
that differ only in their number of learning steps (N1 < N2) after the same warm-up: start-up, compilation,
warm-up and the one closing evaluation cancel out. Each figure is the median over ``repeats``.
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time


def coopac_run_seconds(env: str, algo: str, coop: str, seeds: list[int], warmup: int, learn: int,
                       pairs: int | None = None, seed_batching: str = "auto") -> float:
    from coopac.config import Config
    from coopac.train import Trainer

    with tempfile.TemporaryDirectory() as out:
        cfg = Config(algo=algo, env=env, coop=coop, pairs=pairs, seeds=seeds, steps=warmup + learn, warmup=warmup,
                     eval_every=warmup + learn, eval_episodes=1, checkpoint_every=0, out=out,
                     seed_batching=seed_batching)
        trainer = Trainer(cfg, progress=False, tensorboard=False)
        start = time.perf_counter()
        trainer.run()
        return time.perf_counter() - start


def differential_sps(run_seconds, n1: int, n2: int, repeats: int) -> dict:
    rates = []
    for _ in range(repeats):
        t1 = run_seconds(n1)
        t2 = run_seconds(n2)
        rates.append((n2 - n1) / (t2 - t1))
    return {"median": statistics.median(rates), "all": rates}


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()}


def save(name: str, data: dict) -> str:
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"{name}.json")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(dict(data, machine=machine(), date=time.strftime("%Y-%m-%d %H:%M")), f, indent=2)
    return path
