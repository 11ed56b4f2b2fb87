"""A report's tables as text: one renderer per format (Markdown, LaTeX, CSV)."""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from coopac import paper
from coopac.methods.constants import env_family
from coopac.report.runs import VARIANT_NAMES, Run
from coopac.report.tables import algo_order, budget_note, env_order

BOLD_CAPTIONS = {
    "interval": "**bold** = the 95% bootstrap interval of the difference to the base method lies above 0",
    "mean": "**bold** = mean above the base method's (the paper's convention; no statement of significance)",
}


def markdown(
    rows, envs, title: str, runs: list[Run], with_paper: bool, bold: str = "interval", min_seeds: int = 3
) -> str:
    """A table in Markdown: the cells, the paper's cells beside them (where every run has the paper's 1M
    budget and ``with_paper``), then the differences to the base method."""
    paper_ok = with_paper and all(r.steps == 1_000_000 for r in runs)
    header = ["Method"] + [e for e in envs]
    lines = []
    lines.append(
        f"**{title}** — {budget_note(runs)}. Cells: mean ± std of the pooled final-window "
        f"evaluations over seeds; {BOLD_CAPTIONS[bold]}."
    )
    lines.append("")
    cols = header + ([f"paper {env_family(e)} (-v2)" for e in envs] if paper_ok else [])
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "---|" * len(cols))
    for row in rows:
        cells, better = row.cells, row.better
        vals = [f"**{cells[e].text()}**" if better.get(e) else cells[e].text() if e in cells else "—" for e in envs]
        if paper_ok:
            for e in envs:
                ref = paper.lookup(row.algo, row.coop, env_family(e))
                vals.append("—" if ref is None else f"{ref[0]:.2f} ± {ref[1]:.2f}" + (" ?" if ref[2] else ""))
        lines.append("| " + " | ".join([row.name] + vals) + " |")
    if any(c.evals == 1 for row in rows for c in row.cells.values()):
        lines += ["", "(1 evaluation): the cell's final window holds a single evaluation, so it has no spread."]
    if paper_ok:
        lines.append("")
        lines.append(
            "Paper columns: the seed paper's numbers on MuJoCo -v2 (mujoco-py); ours run Gymnasium -v5, "
            "so they are a rough reference only. `?` = cell the spec marks uncertain."
        )
    diff_rows = [(row.name, row.diffs) for row in rows if row.diffs]
    if diff_rows:
        lines += [
            "",
            f"Differences to the base method (mean final return over seeds, 95% bootstrap interval, "
            f"seeds; intervals and P(X>Y) need at least {min_seeds} seeds in both cells):",
            "",
            "| Method | " + " | ".join(envs) + " |",
            "|" + "---|" * (len(envs) + 1),
        ]
        for name, diffs in diff_rows:
            lines.append("| " + " | ".join([name] + [diffs[e].text() if e in diffs else "—" for e in envs]) + " |")
    return "\n".join(lines) + "\n"


def latex(rows, envs, title: str, runs: list[Run], bold: str = "interval") -> str:
    """A table in LaTeX (booktabs): each cell with its difference to the base method in parentheses."""
    lines = []
    lines.append("% " + title + " -- " + budget_note(runs))
    lines.append("\\begin{tabular}{l" + "c" * len(envs) + "}")
    lines.append("\\toprule")
    lines.append(" & ".join(["Method"] + envs) + " \\\\")
    lines.append("\\midrule")
    for row in rows:
        cells, better, diffs = row.cells, row.better, row.diffs
        vals = []
        for e in envs:
            if e not in cells:
                vals.append("--")
                continue
            c = cells[e]
            spread = " (1 evaluation)" if c.evals == 1 else f" $\\pm$ {c.std:.2f}"
            text = f"{c.mean:.2f}{spread}{c.marks('$^*$')}"
            d = diffs.get(e)
            if d is not None and d.lo is not None:
                text += f" ({d.diff:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}])"
            vals.append(f"\\textbf{{{text}}}" if better.get(e) else text)
        lines.append(" & ".join([row.name.replace("_", "\\_")] + vals) + " \\\\")
    lines.append("\\bottomrule")
    lines.append("\\end{tabular}")
    lines.append(
        "% " + BOLD_CAPTIONS[bold].replace("**", "") + "; in parentheses: difference to the base "
        "and its 95% bootstrap interval over seeds"
    )
    return "\n".join(lines) + "\n"


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None  # not compared: a cell whose seeds are all still going


def table_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "method",
            "algo",
            "coop",
            "env",
            "mean",
            "std_pooled",
            "std_over_seed_finals",
            "seeds",
            "going",
            "partial",
            "bold",
            "diff_to_base",
            "diff_ci_low",
            "diff_ci_high",
            "base_seeds",
            "poi",
            "poi_ci_low",
            "poi_ci_high",
            "paper_mean",
            "paper_std",
        ]
    )
    opt = lambda x: "" if x is None else repr(x)  # noqa: E731
    for row in rows:
        for env, c in row.cells.items():
            ref = paper.lookup(row.algo, row.coop, env_family(env))
            d = row.diffs.get(env)
            diff = ["", "", "", ""] if d is None else [opt(_finite(d.diff)), opt(d.lo), opt(d.hi), d.base_seeds]
            poi = ["", "", ""] if d is None or d.poi is None else [repr(x) for x in d.poi]
            w.writerow(
                [
                    row.name,
                    row.algo,
                    row.coop,
                    env,
                    repr(c.mean),
                    repr(c.std),
                    repr(c.seed_std),
                    c.seeds,
                    c.going,
                    int(c.partial),
                    int(row.better.get(env, False)),
                    *diff,
                    *poi,
                    "" if ref is None else ref[0],
                    "" if ref is None else ref[1],
                ]
            )
    return buf.getvalue()


def by_cell(runs: list[Run]) -> list[Run]:
    """The runs in the tables' order (env, method, variant, configuration), then by seed."""
    envs, algos, variants = env_order(runs), algo_order(runs), list(VARIANT_NAMES)
    return sorted(
        runs,
        key=lambda r: (
            envs.index(r.env),
            algos.index(r.algo),
            variants.index(r.coop) if r.coop in variants else len(variants),
            r.coop,
            r.pairs or -1,
            r.tag,
            r.coop_tag,
            r.seed,
        ),
    )


def seeds_csv(runs: list[Run], root: str) -> str:
    """One row per seed: its cell, the steps it reached of its budget, whether it finished, its final return
    (the mean of its ``window_evaluations``; of the steps reached while it is going), its last evaluation,
    and its run directory relative to the report's root."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["method", "algo", "coop", "env", "seed", "steps", "reached", "finished"]
        + ["final_return", "window_evaluations", "last_return", "run"]
    )
    for r in by_cell(runs):
        name = r.name
        final = repr(r.final) if r.window_values() else ""
        last = repr(r.evals[-1][1]) if r.evals else ""
        w.writerow(
            [
                name,
                r.algo,
                r.coop,
                r.env,
                r.seed,
                r.steps,
                r.reached,
                int(not r.partial),
                final,
                len(r.window_values()),
                last,
                os.path.relpath(r.path, root),
            ]
        )
    return buf.getvalue()


def seeds_markdown(runs: list[Run]) -> str:
    """Every seed's final return, one row per cell and one column per seed, and the mean of the finished
    seeds (the runs the differences compare)."""
    ordered = by_cell(runs)
    seeds = sorted({r.seed for r in runs})
    rows: dict = {}
    for r in ordered:
        rows.setdefault((r.name, r.env), []).append(r)
    lines = [
        "**Per seed** — each seed's final return (the mean of its evaluations in the last 10% of its budget); "
        "a seed still going is marked `*` with the steps it has reached (its window: the last 10% of those). "
        "Mean: of the finished seeds, with their number.",
        "",
        "| Method | Env | " + " | ".join(f"seed {s}" for s in seeds) + " | mean |",
        "|" + "---|" * (len(seeds) + 3),
    ]
    for (name, env), members in rows.items():
        by_seed = {r.seed: r for r in members}
        vals = []
        for s in seeds:
            run = by_seed.get(s)
            if run is None or not run.window_values():
                vals.append("—")
            else:
                vals.append(f"{run.final:.1f}" + ("" if not run.partial else f"* (at {run.reached:,})"))
        done = [r.final for r in members if not r.partial and r.window_values()]
        mean = f"{np.mean(done):.1f} ({len(done)})" if done else "—"
        lines.append("| " + " | ".join([name, env, *vals, mean]) + " |")
    return "\n".join(lines) + "\n"
