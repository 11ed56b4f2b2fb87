"""Shared helpers of the benchmark scripts: where results go and which machine made them, the machine's matmul
rate, a Learner or seed runner without an environment, the one compiled-step timer (``time_steps``), the
one learning-phase steps/s reader (``learning_sps``) and the short timed training run behind it
(``trained_sps``)."""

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


def trained_sps(algo: str, coop: str = "none", *, warmup: int, learn: int, window: int, **config) -> list[float]:
    """Train ``algo`` x ``coop`` (HalfCheetah-v5 unless ``env`` is given) for ``warmup`` uniform steps and
    ``learn`` learning steps in a temporary directory, one 1-episode evaluation per ``window`` steps, no
    checkpoints, and return its first seed's ``learning_sps`` windows; ``config``: any other ``Config`` field
    (``seeds``, ``seed_batching``, ``pairs``, ...). How every benchmark of end-to-end training steps/s runs."""
    import tempfile

    from coopac.config import Config
    from coopac.train import Trainer

    config.setdefault("env", "HalfCheetah-v5")
    with tempfile.TemporaryDirectory() as out:
        cfg = Config(
            algo=algo,
            coop=coop,
            steps=warmup + learn,
            warmup=warmup,
            eval_every=window,
            eval_episodes=1,
            checkpoint_every=0,
            out=out,
            **config,
        )
        trainer = Trainer(cfg, progress=False, tensorboard=False)
        trainer.run()
        return learning_sps(trainer.dirs[0], warmup, window)


def time_steps(runner, state, rows, obs, first: int, calls: int, skip: int = 0):
    """The compiled-step timer every benchmark of the fused update-and-act call uses: one seed's state stepped
    by ``runner.step_fn`` on the learner's schedule for 1-based iterations ``first, first + 1, ...``, each call
    waited for until its action is on the host (the trainer waits so every env step). Returns (state, dispatch
    seconds, total seconds) of the ``calls`` calls after ``skip`` untimed ones; ``rows [n_batches, B, width]``
    and ``obs [o]`` are the same every call (a step's cost does not depend on their values)."""
    import numpy as np

    dispatch, total = [], []
    for i in range(first, first + skip + calls):
        fn = runner.step_fn(runner.learner.schedule(i))
        t0 = time.perf_counter()
        state, action, _ = fn(state, rows, obs)
        t1 = time.perf_counter()
        np.asarray(action)
        if i >= first + skip:
            dispatch.append(t1 - t0)
            total.append(time.perf_counter() - t0)
    return state, dispatch, total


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
    from coopac import coop as variants
    from coopac import methods
    from coopac.config import Config
    from coopac.learner import Learner
    from coopac.methods.constants import resolve_method

    method, consts = resolve_method(methods.get(algo), env)
    cfg = Config(algo=algo, coop=coop, env=env, **config)
    return Learner(method, variants.get(coop), cfg, obs_dim, act_dim, consts)


def runner(algo: str, coop: str = "none", **config):
    """The seed runner (``coopac.seeds``) of ``learner(algo, coop, **config)``, for its ``seed_batching``
    (``auto`` unless given): ``.step``, ``.jitted_step``, ``.init`` and the Learner as ``.learner``."""
    from coopac import seeds

    lrn = learner(algo, coop, **config)
    return seeds.runner(lrn, lrn.cfg.seed_batching)
