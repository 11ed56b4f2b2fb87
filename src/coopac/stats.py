"""The statistics of ``coopac report``: normalisation against fixed references, differences of two cells
over seeds (Welch's t interval and p-value, or a percentile bootstrap), Holm's adjustment of a family of
p-values, the seeds a cell needs for a given power, and the random-policy returns that anchor the
normalisation.

Everything here is deterministic (fixed bootstrap seeds), so a report rebuilt from the same runs prints the
same numbers.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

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
    """The random-policy return of ``env_id``: the table above, else computed once and cached on disk. An id
    a plugin replaced is reported as ``"Pendulum-v1 [module]"``: computed from the env as registered now
    (with the plugin imported), cached under that name."""
    if env_id in RANDOM_RETURNS:
        return RANDOM_RETURNS[env_id]
    path = _cache_path()
    cache = {}
    if os.path.exists(path):
        try:
            with open(path) as f:
                cache = {k: float(v) for k, v in json.load(f).items()}
        except (OSError, ValueError, TypeError, AttributeError, RecursionError):
            cache = {}
    if env_id not in cache:
        try:
            cache[env_id] = random_policy_return(env_id.split(" [")[0])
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


INTERVALS = ("welch", "bootstrap")


@dataclass(frozen=True)
class Comparison:
    """mean(x) - mean(y) over seeds, its interval (``method``: ``welch`` or ``bootstrap``), and Welch's
    two-sided p-value and degrees of freedom (whatever the interval; None where a group has one seed)."""

    diff: float
    lo: float
    hi: float
    p: float | None
    df: float | None
    method: str


def welch_from_stats(mx: float, sx: float, nx: int, my: float, sy: float, ny: int, level: float = 0.95) -> Comparison:
    """Welch's t interval and two-sided p-value of mean x - mean y from each group's mean, standard deviation
    (ddof 1) and size: what a published mean ± std over seeds can be tested with. Both groups need two
    values; with no spread at all the interval is the point and p is 0 (a difference) or 1 (none)."""
    from scipy import stats as st

    if nx < 2 or ny < 2:
        raise ValueError("a Welch comparison needs at least two values in each group")
    diff = float(mx - my)
    vx, vy = sx**2 / nx, sy**2 / ny
    se = math.sqrt(vx + vy)
    if se == 0.0:
        return Comparison(diff, diff, diff, 0.0 if diff else 1.0, float(nx + ny - 2), "welch")
    df = (vx + vy) ** 2 / (vx**2 / (nx - 1) + vy**2 / (ny - 1))
    half = float(st.t.ppf(0.5 + level / 2.0, df)) * se
    p = float(2.0 * st.t.sf(abs(diff) / se, df))
    return Comparison(diff, diff - half, diff + half, p, float(df), "welch")


def welch_difference(x, y, level: float = 0.95) -> Comparison:
    """mean(x) - mean(y), Welch's t interval (Welch-Satterthwaite degrees of freedom) and its two-sided
    p-value. Holds its coverage at small n where a percentile bootstrap over seeds does not (Colas et al.
    2019). Both groups need at least two values."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or y.size < 2:
        raise ValueError("welch_difference needs at least two values in each group")
    return welch_from_stats(x.mean(), x.std(ddof=1), x.size, y.mean(), y.std(ddof=1), y.size, level)


def compare(x, y, method: str = "welch", reps: int = 2000, level: float = 0.95) -> Comparison:
    """The difference of two cells with the interval ``method`` names; p is Welch's either way."""
    if method not in INTERVALS:
        raise UserError(f"unknown --interval {method!r}; choose one of {', '.join(INTERVALS)}")
    welch = welch_difference(x, y, level)
    if method == "welch":
        return welch
    diff, lo, hi = bootstrap_difference(x, y, reps=reps, level=level)
    return Comparison(diff, lo, hi, welch.p, welch.df, "bootstrap")


def holm(pvalues) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (controls the family-wise error rate): the i-th
    smallest of k becomes max over j <= i of min(1, (k - j + 1) p_(j)), returned in the input's order."""
    p = np.asarray(pvalues, dtype=float)
    k = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(k)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (k - rank) * p[i]))
        adjusted[i] = running
    return [float(a) for a in adjusted]


def welch_power(delta: float, sx: float, sy: float, n: int, alpha: float = 0.05) -> float:
    """Power of the two-sided Welch test at level ``alpha`` to detect a true difference ``delta`` with ``n``
    seeds per cell whose standard deviations over seeds are ``sx`` and ``sy`` (noncentral t)."""
    from scipy import stats as st

    var = sx**2 + sy**2
    if var == 0.0:
        return 1.0 if delta else alpha
    df = (n - 1) * var**2 / (sx**4 + sy**4)
    ncp = delta / math.sqrt(var / n)
    crit = float(st.t.ppf(1.0 - alpha / 2.0, df))
    return float(st.nct.sf(crit, df, ncp) + st.nct.cdf(-crit, df, ncp))


def seeds_needed(
    delta: float, sx: float, sy: float, power: float = 0.8, alpha: float = 0.05, limit: int = 1000
) -> int | None:
    """The fewest seeds per cell (both cells the same) at which the two-sided Welch test at ``alpha`` detects
    ``delta`` with at least ``power``, given the cells' standard deviations over seeds; None for a zero
    difference or beyond ``limit``."""
    if delta == 0.0 or not math.isfinite(delta):
        return None
    for n in range(2, limit + 1):
        if welch_power(delta, sx, sy, n, alpha) >= power:
            return n
    return None
