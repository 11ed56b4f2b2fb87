"""A report's tables: one cell per configuration and env, one row per method variant, differences to the
base method run the same way."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopac import paper, stats
from coopac.methods.constants import env_family
from coopac.report.aggregates import probability_of_improvement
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
    """A coop cell against its base: mean over seeds of the final returns minus the base's, its interval
    (Welch's t by default, ``interval``), Welch's p-value, Holm's adjustment over the report's family of
    comparisons, the paper's claimed difference where the paper has both cells at its budget, and the seeds
    per cell a two-sided 5% Welch test needs for 80% power to detect the observed and the claimed difference
    (from the cells' standard deviations over seeds)."""

    diff: float
    lo: float | None  # 95% interval; None below --min-seeds
    hi: float | None
    seeds: int
    base_seeds: int
    poi: tuple[float, float, float] | None = None  # P(X > Y) and its interval, per env
    running: tuple[int, int] = (0, 0)  # seeds still going, of this cell and of the base: not compared
    p: float | None = None  # Welch's two-sided p-value
    interval: str = "welch"
    p_holm: float | None = None  # set once the report's family is known (``adjust``)
    family: tuple[int, int] = (0, 0)  # (comparisons that survive Holm at 5%, comparisons in the family)
    claim: float | None = None  # the paper's Our X minus its X (its -v2 means), where comparable
    sds: tuple[float, float] | None = None  # std over seeds (ddof 1) of the cell's and the base's finals

    def text(self) -> str:
        left = self.running_text()
        if not np.isfinite(self.diff):
            return f"not compared: {left}"
        n = f"n = {self.seeds} vs {self.base_seeds}" + (f"; {left}" if left else "")
        if self.lo is None:
            return f"{self.diff:+.2f} ({n}; no interval below --min-seeds)"
        p = "" if self.p is None else f"; p = {self.p:.3f}"
        poi = "" if self.poi is None else f"; P(X>Y) {self.poi[0]:.2f} [{self.poi[1]:.2f}, {self.poi[2]:.2f}]"
        return f"{self.diff:+.2f} [{self.lo:+.2f}, {self.hi:+.2f}] ({n}{p}{poi})"

    def running_text(self) -> str:
        mine, base = self.running
        parts = [f"{k} seed(s) {who}still going" for k, who in ((mine, ""), (base, "of the base ")) if k]
        return " and ".join(parts) + " left out" if parts else ""

    @property
    def tested(self) -> bool:
        return self.lo is not None and self.p is not None

    def verdict(self) -> str:
        """The reading of the numbers, in a fixed vocabulary: "improvement" (interval above 0), "lower than
        base" (below 0) or "no difference established", with whether Holm's adjustment keeps it."""
        if not self.tested:
            return "not tested"
        assert self.lo is not None and self.hi is not None
        holm = "" if self.p_holm is None else f" (Holm: {'survives' if self.p_holm < 0.05 else 'does not survive'})"
        if self.lo > 0:
            return f"improvement: interval above 0{holm}"
        if self.hi < 0:
            return f"lower than base: interval below 0{holm}"
        return "no difference established"

    def claim_text(self) -> str:
        """Whether the paper's claimed difference lies inside the interval."""
        if self.claim is None or not self.tested:
            return ""
        assert self.lo is not None and self.hi is not None
        inside = self.lo <= self.claim <= self.hi
        return f"{'consistent with' if inside else 'rules out'} the paper's claim ({self.claim:+.1f})"

    def seeds_needed(self) -> dict:
        """{"observed" / "claimed": seeds per cell for 80% power}; a value None is beyond 1000 or undefined."""
        if self.sds is None or not np.isfinite(self.diff):
            return {}
        need = {"observed": stats.seeds_needed(self.diff, *self.sds)}
        if self.claim is not None:
            need["claimed"] = stats.seeds_needed(self.claim, *self.sds)
        return need

    def reading(self) -> str:
        """One line a reviewer can quote: the verdict, the numbers behind it, the paper's claim, the power."""
        if not self.tested:
            return f"{self.verdict()} ({self.text()})"
        assert self.lo is not None and self.hi is not None and self.p is not None
        name = "Welch" if self.interval == "welch" else "bootstrap"
        holm = "" if self.p_holm is None else f", Holm {self.p_holm:.3f}"
        parts = [
            f"{self.verdict()}: {self.diff:+.1f} [{self.lo:+.1f}, {self.hi:+.1f}] (95% {name}, "
            f"n = {self.seeds} vs {self.base_seeds}; p = {self.p:.3f}{holm})"
        ]
        claim = self.claim_text()
        if claim:
            parts.append(claim)
        need = self.seeds_needed()
        if need:
            text = lambda n: "over 1000" if n is None else str(n)  # noqa: E731
            what = [f"{text(need['observed'])} for the observed {self.diff:+.1f}"]
            if "claimed" in need:
                what.append(f"{text(need['claimed'])} for the claimed {self.claim:+.1f}")
            parts.append("seeds per cell for 80% power: " + ", ".join(what))
        return "; ".join(parts)


def seed_finals(runs: list[Run]) -> list[float]:
    """The final returns, by seed, of the runs that finished (a run still going is at another horizon)."""
    return [r.final for r in sorted(runs, key=lambda r: r.seed) if r.window_values() and not r.partial]


def difference(
    runs: list[Run], base_runs: list[Run], min_seeds: int, reps: int, interval: str = "welch"
) -> Difference | None:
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
    if min(len(x), len(y)) < max(min_seeds, 2):
        return Difference(float(np.mean(x) - np.mean(y)), None, None, len(x), len(y), running=running)
    c = stats.compare(x, y, interval, reps=reps)
    sds = (float(np.std(x, ddof=1)), float(np.std(y, ddof=1)))
    d = Difference(c.diff, c.lo, c.hi, len(x), len(y), running=running, p=c.p, interval=interval, sds=sds)
    try:
        d.poi = probability_of_improvement(np.array(x)[:, None], np.array(y)[:, None], reps)
    except ImportError:
        pass
    return d


def adjust(rows_of_tables: list[list[Row]]) -> tuple[int, int]:
    """Holm's adjustment over every tested difference of a report (its family of comparisons): sets each
    one's ``p_holm`` and ``family``; returns (how many survive at 5%, how many there are)."""
    tested = [d for rows in rows_of_tables for row in rows for d in row.diffs.values() if d.tested]
    adjusted = stats.holm([d.p for d in tested])
    family = (sum(p < 0.05 for p in adjusted), len(tested))
    for d, p in zip(tested, adjusted):
        d.p_holm, d.family = p, family
    return family


def paper_claim(algo: str, coop: str, base: str, env: str, runs: list[Run]) -> float | None:
    """The paper's cell of ``coop`` minus its cell of ``base`` (Our X minus X in Table 1, an ablation minus
    Implementation I in Table 2) on ``env``'s family (its -v2 means), where it has both cells and every
    run compared has the paper's 1M budget (its claim is about the end of that budget); else None."""
    if any(r.steps != 1_000_000 for r in runs):
        return None
    mine, other = paper.lookup(algo, coop, env_family(env)), paper.lookup(algo, base, env_family(env))
    if mine is None or other is None:
        return None
    return round(mine[0] - other[0], 2)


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
    interval: str = "welch",
) -> tuple[list[Row], list[str]]:
    """The rows, and the envs in the paper's order. A row is one configuration (``Run.key`` less the env);
    its differences are to the base method with the same non-coop settings. Bold: the difference's interval
    lies above 0 (``bold="interval"``; the interval ``interval`` names) or the mean is above the base's
    (``"mean"``)."""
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
                    row = _row(
                        groups, envs, algo, v, pairs, tag, coop_tag, base_variant, min_seeds, bold, reps, interval
                    )
                    if row is not None:
                        rows.append(row)
    return rows, envs


def _row(groups, envs, algo, v, pairs, tag, coop_tag, base_variant, min_seeds, bold, reps, interval) -> Row | None:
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
        d = None if is_base else difference(mine, base_runs, min_seeds, reps, interval)
        if d is not None and d.tested:
            d.claim = (
                paper_claim(algo, v, base_variant, env, mine + base_runs)
                if (pairs, tag, coop_tag) == (None, "", "")
                else None
            )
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
