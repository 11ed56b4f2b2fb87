"""rliable's aggregates over a report's cells: normalised scores, IQM, probability of improvement, profiles."""

from __future__ import annotations

import contextlib
import warnings
from collections import defaultdict

import numpy as np

from coopac import stats
from coopac.report.runs import Run, group, variant_rank


@contextlib.contextmanager
def rliable_seeded(seed: int = 0):
    """rliable's StratifiedBootstrap draws its resampling indices from NumPy's *global* generator (its
    ``random_state`` argument only reaches arch), so its intervals change from call to call unless that is
    seeded. Seed it for the call, then put the caller's global state back, and silence arch's deprecation of
    the RandomState rliable hands it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(seed)
    finally:
        np.random.set_state(state)


def poi_statistic(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement`` of ``x`` over ``y`` (each [runs, tasks]), to the last
    bit: per task the Mann-Whitney U of x over y divided by runs_x * runs_y (0.5 where the two columns are
    equal), averaged over tasks. rliable gets U from ``scipy.stats.mannwhitneyu``, which also computes an
    exact p-value every bootstrap sample discards (about 4 ms a call); U alone is a count of pairs."""
    per_task = []
    for task in range(x.shape[1]):
        a, b = x[:, task], y[:, task]
        if np.array_equal(a, b):
            per_task.append(0.5)
            continue
        u = np.sum(a[:, None] > b[None, :]) + 0.5 * np.sum(a[:, None] == b[None, :])
        per_task.append(float(u) / (len(a) * len(b)))
    return float(np.mean(per_task))


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int, seed: int = 0) -> tuple[float, float, float]:
    """P(X > Y) of ``x`` over ``y`` (each [runs, tasks]) and its 95% stratified-bootstrap interval (rliable,
    a fresh generator seeded ``seed`` per call): the one estimate of a cell's table and of the aggregates,
    so over one task the two print the same interval."""
    from rliable import library as rly

    with rliable_seeded(seed) as rng:
        point, ci = rly.get_interval_estimates(
            {"p": [x, y]},
            lambda a, b: np.array([poi_statistic(a, b)]),
            reps=reps,
            random_state=rng,
        )
    return float(point["p"][0]), float(ci["p"][0][0]), float(ci["p"][1][0])


def normalised_finals(runs: list[Run], mode: str = "base", min_seeds: int = 1) -> tuple[dict, dict, list]:
    """({(env, algo, coop): per-seed normalised final returns (sorted by seed)}, references, cells left out
    for having fewer than ``min_seeds`` seeds). See ``coopac.stats.normalise`` for ``mode``."""
    finals = defaultdict(list)
    for r in runs:  # a task is a method in one configuration: the tag joins the algo, the coop tag the variant
        if r.window_values() and r.pairs is None and not r.partial:  # finished runs only, as the differences
            algo = r.algo + (f" [{r.tag}]" if r.tag else "")
            coop = r.coop + (f" [{r.coop_tag}]" if r.coop_tag else "")
            finals[(r.env, algo, coop)].append((r.seed, r.final))
    raw = {k: [v for _, v in sorted(vs)] for k, vs in finals.items()}
    norm, refs = stats.normalise(raw, mode)
    few = sorted(k for k, v in norm.items() if len(v) < min_seeds)
    return {k: v for k, v in norm.items() if k not in few}, refs, few


def score_matrix(norm: dict, coop: str, tasks: list[tuple[str, str]]) -> np.ndarray | None:
    """[runs, tasks] for one coop variant over the (env, algo) tasks; runs truncated to the common count."""
    if not tasks or any((env, algo, coop) not in norm for env, algo in tasks):  # no task, or one this variant lacks
        return None
    cols = [norm[(env, algo, coop)] for env, algo in tasks]
    n = min(len(c) for c in cols)
    return np.stack([c[:n] for c in cols], axis=1)


def aggregates(runs: list[Run], reps: int = 2000, seed: int = 0, min_seeds: int = 3, normalise: str = "base") -> dict:
    """IQM per coop variant, probability of improvement over the base, performance profiles (rliable), on the
    normalised final returns of the cells with at least ``min_seeds`` seeds; ``left_out`` lists the others."""
    norm, refs, few = normalised_finals(runs, normalise, min_seeds)
    coops = sorted({k[2] for k in norm}, key=variant_rank)
    base_tasks = sorted({(k[0], k[1]) for k in norm if k[2] == "none"})
    covers: dict[str, list] = {}  # {IQM variant or "X > none": the (env, algo) tasks it is computed over}
    result = {
        "iqm": {},
        "poi": {},
        "tasks": base_tasks,
        "profiles": {},
        "references": refs,
        "left_out": few,
        "normalise": normalise,
        "min_seeds": min_seeds,
        "covers": covers,
    }
    matrices = {}
    for coop in coops:
        tasks = base_tasks if coop == "none" else sorted({(k[0], k[1]) for k in norm if k[2] == coop})
        m = score_matrix(norm, coop, tasks)
        if m is not None and m.size:
            matrices[coop] = m
            covers[coop] = tasks
    if not matrices:
        return result
    with rliable_seeded(seed) as rng:
        return _aggregate(result, norm, matrices, rng, reps)


def _aggregate(result: dict, norm: dict, matrices: dict, rng, reps: int) -> dict:
    from rliable import library as rly
    from rliable import metrics

    point, interval = rly.get_interval_estimates(
        matrices, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps, random_state=rng
    )
    for coop in matrices:
        result["iqm"][coop] = (float(point[coop][0]), float(interval[coop][0][0]), float(interval[coop][1][0]))
    for coop in matrices:
        if coop == "none":
            continue
        tasks = [t for t in sorted({(k[0], k[1]) for k in norm if k[2] == coop}) if (t[0], t[1], "none") in norm]
        x, y = score_matrix(norm, coop, tasks), score_matrix(norm, "none", tasks)
        if x is None or y is None:
            continue
        n = min(len(x), len(y))
        result["poi"][f"{coop} > none"] = probability_of_improvement(x[:n], y[:n], reps)
        result["covers"][f"{coop} > none"] = tasks
    taus = profile_taus(matrices, anchor=1.0 if result["normalise"] == "base" else None)
    profiles, bands = rly.create_performance_profile(matrices, taus, reps=min(reps, 500))
    result["profiles"] = {"taus": taus, "curves": profiles, "bands": bands}
    return result


def profile_taus(matrices: dict, points: int = 101, anchor: float | None = 1.0) -> np.ndarray:
    """The thresholds of a performance profile: where the scores are (their range, 5% either side), widened
    to include ``anchor`` (the base method's 1 with ``--normalise base``; None: nothing) so that the base's
    line is in the picture."""
    scores = np.concatenate([np.ravel(m) for m in matrices.values()])
    lo, hi = float(scores.min()), float(scores.max())
    if anchor is not None:
        lo, hi = min(lo, anchor), max(hi, anchor)
    margin = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1.0)
    return np.linspace(lo - margin, hi + margin, points)


NORMALISE_TEXT = {
    "base": "normalised per (env, method) task as (x - random) / (base - random): random = the env's "
    "uniform-random-policy return, base = the task's base-method mean final return (so the base "
    "method scores 1)",
    "minmax": "normalised per env as (x - min) / (max - min) over the env's runs in this report (0 = worst, "
    "1 = best run; every score moves when a run is added)",
    "none": "raw final returns (not normalised)",
}


def aggregates_markdown(agg: dict) -> str:
    lines = [
        f"**Aggregates** over {len(agg['tasks'])} (env, base method) task(s); final returns "
        f"{NORMALISE_TEXT[agg['normalise']]}; 95% stratified-bootstrap intervals (rliable). What they resample: "
        "the runs within each task, one variant at a time, with the normalisation's references held fixed. "
        "So an IQM interval says how precisely that variant's own score is known, not whether it differs from "
        "its base (the base's uncertainty is not in it: an IQM interval of a variant that excludes 1 is no "
        "test); the comparison is the probability of improvement, which resamples both, and over one task "
        "is the per-cell P(X>Y) of the table. Over several tasks the aggregate is the headline (Agarwal et al. "
        "2021): one test per cell among many finds an interval that excludes 0 by chance.",
        "",
    ]
    if agg["references"] and agg["normalise"] != "none":
        refs = "; ".join(
            f"{k if isinstance(k, str) else ' '.join(k)}: {z:.2f} -> {o:.2f}"
            for k, (z, o) in sorted(agg["references"].items())
        )
        lines += [f"References (0 -> 1): {refs}.", ""]
    if agg["left_out"]:
        lines += [
            f"Left out for fewer than {agg['min_seeds']} seeds: "
            + ", ".join(" ".join(k) for k in agg["left_out"])
            + ".",
            "",
        ]
    covers = agg["covers"]
    fewer = [
        f"{name}: {', '.join(' '.join(t) for t in covers[name])} ({len(covers[name])} of {len(agg['tasks'])})"
        for name in [*agg["iqm"], *agg["poi"]]
        if len(covers[name]) < len(agg["tasks"])
    ]
    if fewer:  # a row over other tasks than the base's is not comparable with the base's row
        lines += [
            "Over fewer tasks than the base (the others have no cell of enough finished seeds): "
            + "; ".join(fewer)
            + ".",
            "",
        ]
    lines += ["| variant | tasks | IQM | 95% CI |", "|---|---|---|---|"]
    for coop, (p, lo, hi) in agg["iqm"].items():
        lines.append(f"| {coop} | {len(covers[coop])} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    if agg["poi"]:
        lines += ["", "| probability of improvement | tasks | P(X > Y) | 95% CI |", "|---|---|---|---|"]
        for name, (p, lo, hi) in agg["poi"].items():
            lines.append(f"| {name} | {len(covers[name])} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    return "\n".join(lines) + "\n"


def no_aggregates_reason(runs: list[Run], min_seeds: int) -> str:
    most = max((len(v) for v in group([r for r in runs if r.window_values() and r.pairs is None]).values()), default=0)
    return (
        f"Aggregates (IQM, probability of improvement, performance profiles) are left out: they need at least "
        f"{min_seeds} seeds in a cell (the bootstrap resamples seeds), and the most this report has is "
        f"{most} (`--min-seeds` sets the minimum).\n"
    )
