"""A report's tables: one cell per configuration and env, one row per method variant, differences to the
base method run the same way."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopac import paper, stats
from coopac.methods.constants import env_family
from coopac.report.aggregates import rliable_seeded
from coopac.report.runs import Run, group, variant_name


@dataclass
class Cell:
    mean: float
    std: float
    seed_std: float
    seeds: int
    partial: bool  # the cell holds only runs still going (reported on what they have)
    evals: int = 0  # evaluations pooled
    going: int = 0  # runs still going left out of a cell of finished runs

    def marks(self, star: str = "*") -> str:
        """What follows the number: ``star`` for a cell of running runs, "(+k going)" for those left out."""
        return (star if self.partial else "") + (f" (+{self.going} going)" if self.going else "")

    def text(self) -> str:
        if not np.isfinite(self.mean):
            return "—"
        spread = " (1 evaluation)" if self.evals == 1 else f" ± {self.std:.2f}"
        return f"{self.mean:.2f}{spread}{self.marks()}"


def shown(runs: list[Run]) -> list[Run]:
    """The runs a cell or curve shows: the finished ones where there are any (a run still going is at another
    point of its curve), else those still going."""
    return [r for r in runs if not r.partial] or runs


def cell(runs: list[Run]) -> Cell | None:
    """A cell of ``shown(runs)``, counting the running runs it leaves out."""
    runs = [r for r in runs if r.window_values()]
    if not runs:
        return None
    shown_runs = shown(runs)
    pooled = np.concatenate([r.window_values() for r in shown_runs])
    finals = np.array([r.final for r in shown_runs])
    return Cell(
        float(pooled.mean()),
        float(pooled.std()),
        float(finals.std()),
        len(shown_runs),
        all(r.partial for r in shown_runs),
        len(pooled),
        len(runs) - len(shown_runs),
    )


@dataclass
class Row:
    """One row of a table: a method variant in one configuration, with its cells per env."""

    name: str
    algo: str
    coop: str
    cells: dict  # env -> Cell
    better: dict  # env -> bold?
    diffs: dict  # env -> Difference to the base method run the same way


@dataclass
class Difference:
    """A coop cell against its base: mean over seeds of the final returns minus the base's."""

    diff: float
    lo: float | None  # 95% bootstrap interval; None below --min-seeds
    hi: float | None
    seeds: int
    base_seeds: int
    poi: tuple[float, float, float] | None = None  # P(X > Y) and its interval, per env
    running: tuple[int, int] = (0, 0)  # seeds still going, of this cell and of the base: not compared

    def text(self) -> str:
        left = self.running_text()
        if not np.isfinite(self.diff):
            return f"not compared: {left}"
        n = f"n = {self.seeds} vs {self.base_seeds}" + (f"; {left}" if left else "")
        if self.lo is None:
            return f"{self.diff:+.2f} ({n}; no interval below --min-seeds)"
        poi = "" if self.poi is None else f"; P(X>Y) {self.poi[0]:.2f} [{self.poi[1]:.2f}, {self.poi[2]:.2f}]"
        return f"{self.diff:+.2f} [{self.lo:+.2f}, {self.hi:+.2f}] ({n}{poi})"

    def running_text(self) -> str:
        mine, base = self.running
        parts = [f"{k} seed(s) {who}still going" for k, who in ((mine, ""), (base, "of the base ")) if k]
        return " and ".join(parts) + " left out" if parts else ""


def seed_finals(runs: list[Run]) -> list[float]:
    """The final returns, by seed, of the runs that finished (a run still going is at another horizon)."""
    return [r.final for r in sorted(runs, key=lambda r: r.seed) if r.window_values() and not r.partial]


def difference(runs: list[Run], base_runs: list[Run], min_seeds: int, reps: int) -> Difference | None:
    """Only finished runs are compared: a seed still going is at another point of its learning curve."""
    x, y = seed_finals(runs), seed_finals(base_runs)
    running = (
        sum(r.partial for r in runs if r.window_values()),
        sum(r.partial for r in base_runs if r.window_values()),
    )
    if not (x or running[0]) or not (y or running[1]):
        return None
    if not x or not y:
        return Difference(float("nan"), None, None, len(x), len(y), running=running)
    if min(len(x), len(y)) < min_seeds:
        return Difference(float(np.mean(x) - np.mean(y)), None, None, len(x), len(y), running=running)
    d = Difference(*stats.bootstrap_difference(x, y, reps=reps), len(x), len(y), running=running)
    try:
        from rliable import library as rly
        from rliable import metrics

        with rliable_seeded(0) as rng:
            pair = {"p": [np.array(x)[:, None], np.array(y)[:, None]]}
            point, ci = rly.get_interval_estimates(
                pair, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=reps, random_state=rng
            )
        d.poi = (float(point["p"][0]), float(ci["p"][0][0]), float(ci["p"][1][0]))
    except ImportError:
        pass
    return d


def env_order(runs: list[Run]) -> list[str]:
    """The runs' envs in the paper's order (HalfCheetah, Hopper, Walker2d, Ant), then any other by name."""
    return sorted(
        {r.env for r in runs}, key=lambda e: (paper.ENVS.index(env_family(e)) if env_family(e) in paper.ENVS else 99, e)
    )


def algo_order(runs: list[Run]) -> list[str]:
    """The runs' methods in the paper's order, then any registered method by name."""
    from coopac.methods import ALGOS

    return [a for a in ALGOS if any(r.algo == a for r in runs)] + sorted({r.algo for r in runs} - set(ALGOS))


def table(
    runs: list[Run],
    variants: tuple[str, ...],
    base_variant: str,
    min_seeds: int = 3,
    bold: str = "interval",
    reps: int = 2000,
) -> tuple[list[Row], list[str]]:
    """The rows, and the envs in the paper's order. A row is one configuration (``Run.key`` less the env);
    its differences are to the base method with the same non-coop settings. Bold: the difference's interval
    lies above 0 (``bold="interval"``) or the mean is above the base's (``"mean"``)."""
    groups = group(runs)
    envs = env_order(runs)
    rows = []
    for algo in algo_order(runs):
        for tag in sorted({k[4] for k in groups if k[1] == algo}):
            mine = {k: v for k, v in groups.items() if k[1] == algo and k[4] == tag}
            present = [v for v in variants if any(k[2] == v for k in mine)]
            if not present or (variants[0] != "none" and len(present) < 2):
                continue
            for v in variants:
                labels = sorted({(k[3], k[5]) for k in mine if k[2] == v}, key=lambda x: (x[0] or -1, x[1]))
                for pairs, coop_tag in labels:
                    row = _row(groups, envs, algo, v, pairs, tag, coop_tag, base_variant, min_seeds, bold, reps)
                    if row is not None:
                        rows.append(row)
    return rows, envs


def _row(groups, envs, algo, v, pairs, tag, coop_tag, base_variant, min_seeds, bold, reps) -> Row | None:
    cells = {}
    for env in envs:
        c = cell(groups.get((env, algo, v, pairs, tag, coop_tag), []))
        if c is not None:
            cells[env] = c
    if not cells:
        return None
    is_base = (v, pairs, coop_tag) == (base_variant, None, "")
    diffs, better = {}, {}
    for env in cells:
        base_runs = groups.get((env, algo, base_variant, None, tag, ""), [])
        mine = groups[(env, algo, v, pairs, tag, coop_tag)]
        d = None if is_base else difference(mine, base_runs, min_seeds, reps)
        if d is not None:
            diffs[env] = d
        if bold == "mean":  # the paper's convention, on the finished runs as the difference
            better[env] = d is not None and bool(np.isfinite(d.diff)) and d.diff > 0
        else:
            better[env] = d is not None and d.lo is not None and d.lo > 0
    return Row(variant_name(algo, v, pairs, tag, coop_tag), algo, v, cells, better, diffs)


def budget_note(runs: list[Run]) -> str:
    budgets = sorted({r.steps for r in runs})
    text = ", ".join(f"{b:,}" for b in budgets)
    note = f"budget{'s' if len(budgets) > 1 else ''} {text} env steps per run"
    if any(b < 1_000_000 for b in budgets):
        which = "shorter" if all(b < 1_000_000 for b in budgets) else "some shorter"
        note += f" ({which} than the paper's 1M: final-return window = last 10% of each run's budget)"
    going = [r for r in runs if r.partial]
    if going:
        reached = sorted({r.reached for r in going})
        at = f"{reached[0]:,}" if len(reached) == 1 else f"{reached[0]:,} to {reached[-1]:,}"
        note += (
            f"; {len(going)} run(s) still going (at {at} steps): left out of a cell that has finished runs (+k"
            " going), a cell of running runs only is reported on what they have (*)"
        )
    return note
