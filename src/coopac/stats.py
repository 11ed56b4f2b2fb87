"""The statistics of ``coopac report``: normalisation against fixed references, differences with bootstrap
intervals over seeds, and the random-policy returns that anchor the normalisation.

Everything here is deterministic (fixed bootstrap seeds), so a report rebuilt from the same runs prints the
same numbers.
"""

from __future__ import annotations

import json
import os

import numpy as np

from coopac.errors import UserError

NORMALISATIONS = ("base", "minmax", "none")

# Mean undiscounted return of a uniform-random policy over 10 episodes of a freshly made env (reset seeds
# 0..9, actions from np.random.default_rng(0)): ``random_policy_return(env)`` printed these (gymnasium 1.4.0,
# mujoco 4.0.1, 2026-12-15). Envs not listed are computed the same way on first use and cached (``random_return``).
RANDOM_RETURNS = {
    "HalfCheetah-v5": -233.6838,
    "Hopper-v5": 31.0893,
    "Walker2d-v5": 5.7322,
    "Ant-v5": -17.1919,
    "Pendulum-v1": -1225.2831,
}


def random_policy_return(env_id: str, episodes: int = 10, seed: int = 0) -> float:
    """Mean return of uniform-random actions in ``env_id`` (episodes reset with seeds seed..seed+episodes-1)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    total = []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        ret, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(rng.uniform(low, high).astype(env.action_space.dtype))
            ret += float(reward)
            done = terminated or truncated
        total.append(ret)
    env.close()
    return float(np.mean(total))


def _cache_path() -> str:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "coopac", "random_returns.json")


def random_return(env_id: str) -> float:
    """The random-policy return of ``env_id``: the table above, else computed once and cached on disk."""
    if env_id in RANDOM_RETURNS:
        return RANDOM_RETURNS[env_id]
    path = _cache_path()
    cache = {}
    if os.path.exists(path):
        try:
            with open(path) as f:
                cache = {k: float(v) for k, v in json.load(f).items()}
        except (OSError, ValueError, TypeError, AttributeError):
            cache = {}
    if env_id not in cache:
        try:
            cache[env_id] = random_policy_return(env_id)
        except Exception as exc:  # an env this machine cannot make: say which and why
            raise UserError(
                f"cannot compute the random-policy return of {env_id!r} for --normalise base "
                f"({type(exc).__name__}: {exc}); use --normalise minmax or none"
            ) from None
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as f:
            json.dump(cache, f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    return cache[env_id]


def normalise(finals: dict, mode: str, random_of=random_return) -> tuple[dict, dict]:
    """Per-seed normalised final returns.

    ``finals``: {(env, algo, coop): [final return per seed]}. Returns ({key: np.array}, {env or (env, algo):
    (zero, one)}) where each score is (x - zero) / (one - zero):

    * ``base``: zero = the env's random-policy return, one = the mean final return of the *base* method
      (``coop == "none"``) of the same (env, algo) task; the base method scores 1 on average. A task without
      base runs is left out. Scores of one task depend on that task's runs only.
    * ``minmax``: zero, one = the worst and best final return of any run of that env in ``finals``
      (every score moves when a run is added);
    * ``none``: the raw returns (zero 0, one 1).
    """
    if mode not in NORMALISATIONS:
        raise UserError(f"unknown --normalise {mode!r}; choose one of {', '.join(NORMALISATIONS)}")
    refs, out = {}, {}
    for key, values in finals.items():
        env, algo, _ = key
        if mode == "none":
            zero, one = 0.0, 1.0
        elif mode == "minmax":
            pooled = [v for (e, _, _), vs in finals.items() if e == env for v in vs]
            zero, one = min(pooled), max(pooled)
            if one <= zero:
                one = zero + 1.0
        else:
            base = finals.get((env, algo, "none"))
            if not base:
                continue
            zero, one = random_of(env), float(np.mean(base))
            if one == zero:
                raise UserError(
                    f"{env} {algo}: the base method's mean final return equals the random "
                    "policy's; --normalise base has no scale (use minmax or none)"
                )
        refs[env if mode == "minmax" else (env, algo)] = (zero, one)
        out[key] = (np.asarray(values, dtype=float) - zero) / (one - zero)
    return out, refs


def bootstrap_difference(x, y, reps: int = 2000, seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """mean(x) - mean(y) and its percentile bootstrap interval, resampling the seeds of each group
    independently with replacement (``reps`` times, a fixed seed)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size == 0 or y.size == 0:
        raise ValueError("bootstrap_difference needs at least one value in each group")
    rng = np.random.default_rng(seed)
    bx = x[rng.integers(0, x.size, size=(reps, x.size))].mean(axis=1)
    by = y[rng.integers(0, y.size, size=(reps, y.size))].mean(axis=1)
    diffs = bx - by
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(diffs, [alpha, 1.0 - alpha])
    return float(x.mean() - y.mean()), float(lo), float(hi)


def bootstrap_mean_band(curves: np.ndarray, reps: int = 1000, seed: int = 0, level: float = 0.95):
    """Mean over seeds of ``curves [seeds, steps]`` and the percentile bootstrap interval of that mean at each
    step (seeds resampled with replacement)."""
    curves = np.asarray(curves, dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, curves.shape[0], size=(reps, curves.shape[0]))
    means = curves[idx].mean(axis=1)  # [reps, steps]
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha], axis=0)
    return curves.mean(axis=0), lo, hi
