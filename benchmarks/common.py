"""Shared helpers of the benchmark scripts: where results go and which machine made them."""

from __future__ import annotations

import csv
import json
import os
import platform
import statistics
import time


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()}


def save(name: str, data: dict) -> str:
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"{name}.json")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(dict(data, machine=machine(), date=time.strftime("%Y-%m-%d %H:%M")), f, indent=2)
    return path


def learning_sps(seed_dir: str, warmup: int, window: int) -> list[float]:
    """The learning phase's steps/s windows of a run, from its ``timing.csv`` (each window's steps/s excludes
    evaluation time), without the first learning window (compilation, first updates)."""
    with open(os.path.join(seed_dir, "timing.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    return [float(r["sps"]) for r in rows if int(r["step"]) > warmup + window]


def matmul_gflops(reps: int = 20) -> dict:
    """The machine's f32 matmul rate, all cores allowed, in GFLOP/s: ``"chained_256"``, 100 dependent
    256 x 256 x 256 matmuls in one call (the networks' layer size with no dispatch or small ops: the
    practical ceiling of an update), and ``"dense_1024"``, one 1024 x 1024 x 1024 matmul (what the CPU can
    do at all). A step's FLOP count (XLA's cost analysis) over its time, set against these, says how much
    of the machine it already uses."""
    import jax
    import jax.numpy as jnp

    def rate(fn, args, flops):
        fn(*args).block_until_ready()
        runs = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn(*args).block_until_ready()
            runs.append(time.perf_counter() - t0)
        return flops / statistics.median(runs) / 1e9

    x, w = jnp.ones((256, 256)), jnp.full((256, 256), 1.0 / 256)
    chain = jax.jit(lambda x, w: jax.lax.fori_loop(0, 100, lambda _, y: jnp.tanh(y @ w), x))
    big = jnp.ones((1024, 1024))
    return {
        "chained_256": rate(chain, (x, w), 100 * 2 * 256**3),
        "dense_1024": rate(jax.jit(jnp.matmul), (big, big), 2 * 1024**3),
    }


def learner(algo: str, coop: str = "none", env: str = "HalfCheetah-v5", obs_dim: int = 17, act_dim: int = 6, **config):
    """A ``Learner`` for ``algo`` x ``coop`` at an environment's sizes (HalfCheetah-v5's by default), with the
    method's constants for that environment and any other ``Config`` fields in ``config``: how every
    benchmark that times the compiled update builds one, without an environment."""
    from coopac import methods
    from coopac.config import Config
    from coopac.learner import Learner
    from coopac.methods.constants import resolve

    method = methods.get(algo)
    cfg = Config(algo=algo, coop=coop, env=env, **config)
    return Learner(method, coop, cfg, obs_dim, act_dim, resolve(algo, env, {}, method.choices))
