"""A report's tables as text: one renderer per format (Markdown, LaTeX, CSV)."""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from coopac import paper
from coopac.methods.constants import env_family
from coopac.report.runs import Run, variant_rank
from coopac.report.tables import algo_order, budget_note, env_order

BOLD_CAPTIONS = {
    "interval": "**bold** = the 95% {interval} interval of the difference to the base method lies above 0",
    "mean": "**bold** = mean above the base method's (the paper's convention; no statement of significance)",
}
INTERVAL_TEXT = {
    "welch": "Welch's t interval (Welch-Satterthwaite degrees of freedom)",
    "bootstrap": "percentile bootstrap (the seeds of each cell resampled independently, fixed seed)",
}


def md_text(text) -> str:
    """Text from the runs' files as Markdown prints it, never as markup: on one line, HTML's ``& < >`` as
    entities, a table's ``|`` escaped."""
    text = " ".join(str(text).split())
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("|", "\\|")


def bold_caption(bold: str, interval: str = "welch") -> str:
    return BOLD_CAPTIONS[bold].format(interval="Welch" if interval == "welch" else "bootstrap")


def markdown(
    rows,
    envs,
    title: str,
    runs: list[Run],
    with_paper: bool,
    bold: str = "interval",
    min_seeds: int = 3,
    interval: str = "welch",
) -> str:
    """A table in Markdown: the cells, the paper's cells beside them (where every run has the paper's 1M
    budget and ``with_paper``), then the differences to the base method."""
    paper_ok = with_paper and all(r.steps == 1_000_000 for r in runs)
    header = ["Method"] + [e for e in envs]
    lines = []
    lines.append(
        f"**{title}** — {budget_note(runs)}. Cells: mean ± std of the pooled final-window "
        f"evaluations over seeds; {bold_caption(bold, interval)}."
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
            f"Differences to the base method (mean final return over seeds, 95% {INTERVAL_TEXT[interval]}, "
            f"seeds, Welch's two-sided p, P(X>Y) with its stratified-bootstrap interval; intervals and P(X>Y) "
            f"need at least {max(min_seeds, 2)} seeds in both cells):",
            "",
            "| Method | " + " | ".join(envs) + " |",
            "|" + "---|" * (len(envs) + 1),
        ]
        for name, diffs in diff_rows:
            lines.append("| " + " | ".join([name] + [diffs[e].text() if e in diffs else "—" for e in envs]) + " |")
    return "\n".join(lines) + "\n"


def latex(rows, envs, title: str, runs: list[Run], bold: str = "interval", interval: str = "welch") -> str:
    """A table in LaTeX (booktabs): each cell with its difference to the base method in parentheses."""
    lines = []
    lines.append("% " + title + " -- " + budget_note(runs))
    lines.append("\\begin{tabular}{l" + "c" * len(envs) + "}")
    lines.append("\\toprule")
    lines.append(" & ".join(["Method"] + [e.replace("_", "\\_") for e in envs]) + " \\\\")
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
        "% " + bold_caption(bold, interval).replace("**", "") + "; in parentheses: difference to the base "
        f"and its 95% {'Welch' if interval == 'welch' else 'bootstrap'} interval over seeds"
    )
    return "\n".join(lines) + "\n"


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None  # not compared: a cell whose seeds are all still going


TABLE_CSV_COLUMNS = (
    "method", "algo", "coop", "env", "mean", "std_pooled", "std_over_seed_finals", "seeds", "going", "partial",
    "bold", "diff_to_base", "diff_ci_low", "diff_ci_high", "interval", "p_welch", "p_holm", "paper_claim",
    "seeds_needed_observed", "seeds_needed_claimed", "base_seeds", "poi", "poi_ci_low", "poi_ci_high",
    "paper_mean", "paper_std",
)  # fmt: skip


def _opt(x) -> str:
    return "" if x is None else repr(x)


def _diff_columns(d) -> list:
    """The difference-to-base columns of one cell (empty for a base row)."""
    if d is None:
        return [""] * 13
    need = d.seeds_needed() if d.tested else {}
    cols = [_opt(_finite(d.diff)), _opt(d.lo), _opt(d.hi), d.interval if d.tested else "", _opt(d.p)]
    cols += [_opt(d.p_holm), _opt(d.claim), _opt(need.get("observed")), _opt(need.get("claimed")), d.base_seeds]
    return cols + (["", "", ""] if d.poi is None else [repr(x) for x in d.poi])


def table_csv(rows) -> str:
    """A table's rows as CSV (``TABLE_CSV_COLUMNS``), every number at full precision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TABLE_CSV_COLUMNS)
    for row in rows:
        for env, c in row.cells.items():
            ref = paper.lookup(row.algo, row.coop, env_family(env))
            w.writerow(
                [row.name, row.algo, row.coop, env, repr(c.mean), repr(c.std), repr(c.seed_std), c.seeds, c.going]
                + [int(c.partial), int(row.better.get(env, False)), *_diff_columns(row.diffs.get(env))]
                + (["", ""] if ref is None else [ref[0], ref[1]])
            )
    return buf.getvalue()


def by_cell(runs: list[Run]) -> list[Run]:
    """The runs in the tables' order (env, method, variant, configuration), then by seed."""
    envs, algos = env_order(runs), algo_order(runs)
    return sorted(
        runs,
        key=lambda r: (
            envs.index(r.env),
            algos.index(r.algo),
            variant_rank(r.coop),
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
                mark = "†" if run.replaced else ""
                vals.append(f"{run.final:.1f}{mark}" + ("" if not run.partial else f"* (at {run.reached:,})"))
        done = [r.final for r in members if not r.partial and r.window_values()]
        mean = f"{np.mean(done):.1f} ({len(done)})" if done else "—"
        lines.append("| " + " | ".join([name, env, *vals, mean]) + " |")
    notes = [replacement_note(r) for r in ordered if r.replaced]
    if notes:
        lines += ["", "† its rows replaced those of an earlier run of the seed (a rerun from zero that differed):", ""]
        lines += notes
    return "\n".join(lines) + "\n"


def replacement_note(run: Run) -> str:
    parts = []
    for rep in run.replaced:
        derived = " (derived from the git history)" if rep.get("derived") else ""
        where = f" made on {rep['replaced_cpu']}" if rep.get("replaced_cpu") else ""
        if rep.get("window") and rep.get("replaced_window_mean") is not None:
            lo, hi = rep["window"]
            change = (
                f"mean evaluation over ({lo - run.eval_every:,}, {hi:,}], the final window of the steps both hold: "
                f"{rep['replaced_window_mean']:.1f} replaced, {rep['new_window_mean']:.1f} now"
            )
        else:
            change = "no steps in common"
        first = rep.get("first_difference")
        parts.append(
            f"{rep['replaced_evaluations']} evaluation(s){where}, first differing at step "
            f"{first if first is None else f'{first:,}'}; {change}{derived}"
        )
    return f"- {run.name}, {run.env}, seed {run.seed}: " + "; ".join(parts) + "."


def provenance_markdown(runs: list[Run]) -> str:
    """Per cell: the segments its seeds ran in (each start or resume), the CPU kinds and commits they span,
    and how many of those records were derived (runs made before segments.jsonl) rather than recorded."""
    lines = [
        "**Provenance** — the segments (starts and resumes) of each cell's seeds, from each seed's "
        "`segments.jsonl`; a run made before that record has one segment derived from its `config.json` (the "
        "first segment's machine; later ones unrecorded). XLA's last bits depend on the CPU kind and count, "
        "so seeds of several kinds are the same distribution, not the same digits.",
        "",
        "| Method | Env | seeds | segments | CPU kinds (seeds) | commits | derived |",
        "|---|---|---|---|---|---|---|",
    ]
    cells: dict = {}
    for r in by_cell(runs):
        cells.setdefault((r.name, r.env), []).append(r)
    for (name, env), members in cells.items():
        kinds: dict = {}
        commits, derived, count = set(), 0, 0
        for r in members:
            for seg in r.segments:
                count += 1
                derived += bool(seg.get("derived"))
                v = seg.get("versions") or {}
                kinds.setdefault(v.get("cpu") or "unrecorded", set()).add(r.seed)
                if v.get("git"):
                    commits.add(v["git"][:8])
        kind_text = ", ".join(f"{md_text(k)} ({len(v)})" for k, v in sorted(kinds.items(), key=lambda kv: str(kv[0])))
        lines.append(
            f"| {name} | {env} | {len(members)} | {count} | {kind_text} | {len(commits) or 'unrecorded'} | {derived} |"
        )
    return "\n".join(lines) + "\n"


def readings_markdown(rows_of_tables: list[list], envs_of_tables: list[list[str]], family: tuple[int, int]) -> str:
    """The report's reading of every compared cell, one line each, in the fixed vocabulary of
    ``Difference.verdict``; with the family's Holm count. README.md and docs quote these lines."""
    survive, k = family
    lines = [
        f"**Readings** — generated from the numbers: the verdict follows the 95% interval of the difference; "
        f"Holm's adjustment is over this report's {k} tested comparison(s), of which {survive} survive(s) at 5%; "
        "the paper's claim is its Our X minus its X (-v2, 1M steps) where it has both cells and the runs have "
        "its budget; seeds per cell for 80% power: two-sided 5% Welch test, from the cells' standard "
        "deviations over seeds.",
        "",
    ]
    for rows, envs in zip(rows_of_tables, envs_of_tables):
        for row in rows:
            for env in envs:
                d = row.diffs.get(env)
                if d is not None and np.isfinite(d.diff):
                    lines.append(f"- {row.name}, {env}: {d.reading()}.")
    return "\n".join(lines) + "\n"


def summary_markdown(rows_of_tables: list[list], envs_of_tables: list[list[str]], runs: list[Run]) -> str:
    """One compact table of the report's cells for a page to quote: seeds, final return, the difference to
    the base with its interval, Welch's p with Holm's, the verdict and the paper's cell and claim."""
    paper_ok = all(r.steps == 1_000_000 for r in runs)
    head = ["Method", "Env", "seeds", "final return", "vs base (95% interval)", "p (Holm)", "reading"]
    head += ["paper (-v2)", "paper's claim"] if paper_ok else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rows, envs in zip(rows_of_tables, envs_of_tables):
        for row in rows:
            for env in envs:
                c = row.cells.get(env)
                if c is None:
                    continue
                d = row.diffs.get(env)
                vs = p = reading = ""
                if d is not None and np.isfinite(d.diff):
                    vs = f"{d.diff:+.1f}" + ("" if d.lo is None else f" [{d.lo:+.1f}, {d.hi:+.1f}]")
                    p = "" if d.p is None else f"{d.p:.3f}" + ("" if d.p_holm is None else f" ({d.p_holm:.3f})")
                    reading = d.verdict().replace(": interval above 0", "").replace(": interval below 0", "")
                    reading += f"; {d.claim_text().split(' (')[0]}" if d.claim_text() else ""
                elif d is not None:
                    reading = d.text()
                cells = [row.name, env, f"{c.seeds}{c.marks()}", f"{c.mean:.1f} ± {c.std:.1f}", vs, p, reading]
                if paper_ok:
                    ref = paper.lookup(row.algo, row.coop, env_family(env))
                    claim = "" if d is None or d.claim is None else f"{d.claim:+.1f}"
                    cells += ["—" if ref is None else f"{ref[0]:.1f} ± {ref[1]:.1f}", claim]
                lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def published_markdown(runs: list[Run]) -> str:
    """Each cell that has a published reference at its budget and settings (``paper.REFERENCES``) against it: the same
    per-seed statistic of our finished seeds, mean (std over seeds), and Welch's test from the published mean,
    std and seed count. Empty where no cell has one."""
    from coopac import stats
    from coopac.report.runs import group

    lines = []
    for key, members in group(runs).items():
        env, algo, coop, pairs = key[:4]
        done = [r for r in sorted(members, key=lambda r: r.seed) if not r.partial]
        settings, refs = paper.REFERENCES.get((algo, coop, env_family(env), members[0].steps), ({}, []))
        same = all(r.settings.get(k) == v for r in members for k, v in settings.items())
        if pairs is not None or len(done) < 2 or not refs or not same:
            continue
        for first, last, mean, std, seeds, label in refs:
            ours = np.array([np.mean([v for s, v in r.evals if first <= s <= last]) for r in done])
            c = stats.welch_from_stats(ours.mean(), ours.std(ddof=1), len(ours), mean, std, seeds)
            verdict = "above it" if c.lo > 0 else "below it" if c.hi < 0 else "no difference established"
            lines.append(
                f"| {members[0].name} | {env} | {label} | {ours.mean():.1f} ({ours.std(ddof=1):.1f}), {len(ours)} "
                f"| {mean:.1f} ({std:.1f}), {seeds} | {c.diff:+.1f} [{c.lo:+.1f}, {c.hi:+.1f}] | {c.p:.3f} "
                f"| {verdict} |"
            )
    if not lines:
        return ""
    head = [
        "**Against published references** — our finished seeds' statistic, mean (std over seeds), seeds; the "
        "published one; the difference with its 95% Welch interval and p, from the published mean, std and "
        "seed count.",
        "",
        "| Method | Env | statistic | ours | published | difference | p | reading |",
        "|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + lines) + "\n"
