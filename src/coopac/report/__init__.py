"""``coopac report RUNS_DIR``: the paper's tables, rliable aggregates and learning curves from run directories.

Definitions (written into every report):
  * final return of a seed: the mean of its evaluations in the last 10% of its training budget (the last
    100k of 1M steps, spec A23), i.e. ``step > steps - window``;
  * table cell: mean +- std of the *pooled* evaluations in that window over all seeds (population std, as
    spec A23 reads the paper's "standard deviation of these rewards"); the CSV also has the std over seeds of
    the per-seed final returns;
  * a run still going is reported in its cell on the evaluations it has, marked with ``*`` (its window is
    the last 10% of the steps it has reached), and left out of the differences and the aggregates, which
    compare finished runs only (a run still going is at another point of its learning curve);
  * per seed (seeds.md, seeds.csv): every seed's final return, the steps it reached and whether it finished,
    and the mean of each cell's finished seeds; a seed whose rows replaced an earlier run's (replaced.json)
    is marked and its note gives both runs' means over the final window of the steps both hold;
  * provenance (provenance.md): per cell, the segments (starts and resumes, segments.jsonl) of its seeds
    and the CPU kinds and commits they span;
  * difference of a coop cell to its base: mean over seeds of the final returns minus the base's, with a 95%
    interval, ``--interval``: ``welch`` (default) Welch's t interval with Welch-Satterthwaite degrees of
    freedom, which keeps its coverage at 5 seeds, or ``bootstrap`` (percentile, the seeds of each cell
    resampled independently, 2000 times, fixed seed), which is too narrow at so few; Welch's two-sided p
    either way, and the probability of improvement P(X > Y) per env (rliable's stratified bootstrap, the
    same estimate as in the aggregates); only where both cells have at least ``--min-seeds`` seeds (and 2).
    **Bold** marks a coop cell whose interval lies above 0 (``--bold mean``: whose mean is above the
    base's, the paper's convention);
  * the family: every tested difference of the report; Holm's step-down adjustment of their p-values, and
    how many survive at 5%;
  * summary.md: every cell in one compact table (seeds, final return, the difference with its interval, p
    and Holm's p, the verdict, the paper's cell and claim), the table the README quotes;
  * published.md, where a cell has a published reference at its budget (``coopac.paper.REFERENCES``): the
    same per-seed statistic of its finished seeds against it, Welch's test from the published mean, std and
    seed count;
  * readings (readings.md): per compared cell, one line generated from those numbers: "improvement:
    interval above 0" / "lower than base: interval below 0" (each with whether Holm keeps it) / "no
    difference established"; "consistent with" / "rules out the paper's claim" (its Our X minus its X, where
    it has both cells and the runs have its 1M budget: the claim inside or outside the interval); and the
    seeds per cell a two-sided 5% Welch test needs for 80% power to detect the observed and the claimed
    difference, from the cells' standard deviations over seeds;
  * normalised score (for the aggregates), ``--normalise``: ``base`` (default) (x - random) / (base -
    random) per (env, method) task, random = the env's uniform-random-policy return (``coopac.stats``), base
    = the mean final return of that task's base method, so the base scores 1 and a score depends on its
    own task's runs only; ``minmax`` (x - min) / (max - min) over the env's runs in the report; ``none``;
  * plugins: a run trained with ``--import MODULE`` is read only where MODULE is imported here (``--import``):
    coopac imports no module a run directory names, so a report runs no code of the runs it reads; such a
    run is left out, saying so, otherwise;
  * aggregates (IQM with 95% stratified-bootstrap intervals, probability of improvement of each coop
    variant over its base, performance profiles; rliable) use only cells with at least ``--min-seeds``
    seeds (default 3: the bootstrap resamples seeds), and are left out, saying why, where none has.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings

from coopac import paper, rundir, stats
from coopac.errors import StorageError, UserError, storage_error
from coopac.report.aggregates import (
    aggregates,
    aggregates_markdown,
    no_aggregates_reason,
    normalised_finals,
    profile_taus,
    rliable_seeded,
    score_matrix,
)
from coopac.report.figures import learning_curves, profile_plot
from coopac.report.render import (
    BOLD_CAPTIONS,
    latex,
    markdown,
    md_text,
    provenance_markdown,
    published_markdown,
    readings_markdown,
    seeds_csv,
    seeds_markdown,
    summary_markdown,
    table_csv,
)
from coopac.report.runs import Run, group, scan, settings_of, title, variant_name
from coopac.report.tables import Cell, Difference, Row, adjust, table

__all__ = [
    "Cell",
    "Difference",
    "Row",
    "Run",
    "aggregates",
    "aggregates_markdown",
    "add_parser",
    "cmd_report",
    "group",
    "latex",
    "learning_curves",
    "make_report",
    "markdown",
    "no_aggregates_reason",
    "normalised_finals",
    "profile_plot",
    "profile_taus",
    "readings_markdown",
    "rliable_seeded",
    "scan",
    "score_matrix",
    "seeds_csv",
    "seeds_markdown",
    "settings_of",
    "table",
    "table_csv",
    "title",
    "variant_name",
]


def make_report(
    root: str,
    out: str,
    reps: int = 2000,
    min_seeds: int = 3,
    normalise: str = "base",
    bold: str = "interval",
    interval: str = "welch",
    imports: list | tuple = (),
) -> dict:
    """Write report.md, the tables (md, tex, csv), the readings, aggregates and figures for the runs below
    ``root``."""
    if not isinstance(reps, int) or reps < 1:
        raise UserError(f"--reps must be a positive integer, got {reps}")
    if not isinstance(min_seeds, int) or min_seeds < 1:
        raise UserError(f"--min-seeds must be a positive integer, got {min_seeds}")
    if normalise not in stats.NORMALISATIONS:
        raise UserError(f"unknown --normalise {normalise!r}; choose one of {', '.join(stats.NORMALISATIONS)}")
    if bold not in BOLD_CAPTIONS:
        raise UserError(f"unknown --bold {bold!r}; choose one of {', '.join(BOLD_CAPTIONS)}")
    if interval not in stats.INTERVALS:
        raise UserError(f"unknown --interval {interval!r}; choose one of {', '.join(stats.INTERVALS)}")
    from coopac import plugins

    plugins.load(list(imports))  # the plugins that register the runs' methods and envs, before reading them
    if imports and not isinstance(imports, (list, tuple)):
        raise UserError(f"imports must be a list of module names, got {imports!r}")
    skipped: list = []
    runs = scan(root, skipped)
    if not runs and skipped:  # there are runs, none usable: say why, as the report's Skipped section would
        path, reason = skipped[0]
        more = f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else ""
        raise UserError(f"no usable run below {root!r}: {path}: {reason}{more}")
    if not runs:
        raise UserError(f"no run directories (with config.json) below {root!r}")
    rundir.check_out_dir(out)
    os.makedirs(out, exist_ok=True)
    stage = tempfile.mkdtemp(dir=out, prefix=".tmp-report-")  # every file first here: all of them or none
    try:
        staged = _build(root, runs, skipped, stage, reps, min_seeds, normalise, bold, interval)
        written = {}
        for name in staged:
            written[name] = os.path.join(out, name)
            os.replace(os.path.join(stage, name), written[name])
    except StorageError:
        raise
    except OSError as exc:  # a figure that could not be saved, a move that failed
        raise storage_error(exc, out, "the report") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return written


class _Stage:
    """The directory a report is written into, and the names written so far."""

    def __init__(self, path: str):
        self.path = path
        self.written: list[str] = []

    def write(self, name: str, text: str) -> None:
        self.written.append(name)
        rundir.atomic_write_text(os.path.join(self.path, name), text)


def _build(root, runs, skipped, stage, reps, min_seeds, normalise, bold, interval) -> list[str]:
    """Every file of the report written into ``stage``; returns their names."""
    out = _Stage(stage)
    parts = [f"# coopac report: {root}\n", __doc__.split("\n\n", 1)[1], ""]
    most_seeds = max(len(v) for v in group(runs).values())
    if most_seeds == 1:
        parts += [
            "**Single runs.** Every cell of this report holds one seed: the tables and curves show single "
            "runs and support no claim that one method is better than another (differences carry no "
            "interval, nothing is bold, and no aggregates are computed from one seed).\n",
            "",
        ]
    tables_md = _tables(out, runs, reps, min_seeds, bold, interval)
    md = seeds_markdown(runs)
    out.write("seeds.md", md)
    out.write("seeds.csv", seeds_csv(runs, root))
    seeds_part = [md, ""]
    md = provenance_markdown(runs)
    out.write("provenance.md", md)
    seeds_part += [md, ""]
    agg, agg_part = _aggregates(out, runs, reps, min_seeds, normalise)
    if agg is not None and len(agg["tasks"]) > 1:  # over several tasks the aggregate is the headline
        parts += agg_part + tables_md + seeds_part
    else:
        parts += tables_md + seeds_part + agg_part
    for algo in sorted({r.algo for r in runs}):
        if learning_curves(runs, os.path.join(stage, f"curves_{algo}.png"), algo):
            parts.append(f"![{algo} learning curves](curves_{algo}.png)\n")
            out.written.append(f"curves_{algo}.png")
    if skipped:
        parts += ["**Skipped**:", ""]
        parts += [f"- `{path.replace('`', chr(39))}`: {md_text(reason)}" for path, reason in skipped] + [""]
    out.write("report.md", "\n".join(parts))
    return out.written


def _tables(out: _Stage, runs, reps, min_seeds, bold, interval) -> list[str]:
    """Tables 1 and 2 (md, tex, csv), the readings, the summary and the published numbers; their markdown."""
    built = []
    for name, variants, heading in (
        ("table1", paper.TABLE_VARIANTS[1], "Table 1 (final return)"),
        ("table2", paper.TABLE_VARIANTS[2], "Table 2 (ablations, Implementation I)"),
    ):
        rows, envs = table(runs, variants, variants[0], min_seeds=min_seeds, bold=bold, reps=reps, interval=interval)
        if rows:
            built.append((name, heading, rows, envs))
    family = adjust([rows for _, _, rows, _ in built])
    tables_md = []
    for name, heading, rows, envs in built:
        md = markdown(rows, envs, heading, runs, with_paper=True, bold=bold, min_seeds=min_seeds, interval=interval)
        tex = latex(rows, envs, heading, runs, bold=bold, interval=interval)
        for ext, text in (("md", md), ("tex", tex), ("csv", table_csv(rows))):
            out.write(f"{name}.{ext}", text)
        tables_md += [md, ""]
    if any(d.tested for _, _, rows, _ in built for row in rows for d in row.diffs.values()):
        md = readings_markdown([rows for _, _, rows, _ in built], [envs for _, _, _, envs in built], family)
        out.write("readings.md", md)
        tables_md += [md, ""]
    if built:
        out.write("summary.md", summary_markdown([b[2] for b in built], [b[3] for b in built], runs))
    md = published_markdown(runs)
    if md:
        out.write("published.md", md)
        tables_md += [md, ""]
    return tables_md


def _aggregates(out: _Stage, runs, reps, min_seeds, normalise) -> tuple[dict | None, list[str]]:
    """The cross-task aggregates (md, csv, performance profiles): (them or None without rliable, markdown)."""
    part: list[str] = []
    agg = None
    try:
        with warnings.catch_warnings():  # rliable hands arch a RandomState, which arch now deprecates
            warnings.simplefilter("ignore", FutureWarning)
            agg = aggregates(runs, reps=reps, min_seeds=min_seeds, normalise=normalise)
    except ImportError:
        part.append("(aggregates need rliable: pip install 'coopac[report]')\n")
    if agg is not None and agg["iqm"]:
        md = aggregates_markdown(agg)
        part += [md, ""]
        lines: list[list] = [["kind", "name", "point", "ci_low", "ci_high", "tasks"]]
        for kind in ("iqm", "poi"):
            lines += [[kind, k, *v, len(agg["covers"][k])] for k, v in agg[kind].items()]
        out.write("aggregates.md", md)
        out.write("aggregates.csv", "\n".join(",".join(map(str, r)) for r in lines) + "\n")
        if profile_plot(agg, os.path.join(out.path, "profiles.png")):
            part.append("![performance profiles](profiles.png)\n")
            out.written.append("profiles.png")
    elif agg is not None:
        part += [no_aggregates_reason(runs, min_seeds), ""]
    return agg, part


def add_arguments(p) -> None:
    """``coopac report``'s flags, on the parser ``coopac.cli`` made for it."""
    p.add_argument("runs", nargs="?", default=None, help="root of the run directories (e.g. runs/)")
    p.add_argument(
        "--storage", default=None, metavar="URI", help="read the runs from storage instead (sweep --storage)"
    )
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap repetitions (default 2000)")
    p.add_argument(
        "--min-seeds", type=int, default=3, help="seeds a cell needs for intervals, P(X>Y) and aggregates (default 3)"
    )
    p.add_argument(
        "--normalise",
        default="base",
        help="aggregates' normalisation: base (default; random "
        "policy -> 0, the task's base method -> 1), minmax (over the report's runs) or none",
    )
    p.add_argument(
        "--interval",
        default="welch",
        help="interval of a difference between two cells: welch (default; Welch's t, which holds its coverage "
        "at 5 seeds) or bootstrap (percentile, too narrow at few seeds)",
    )
    p.add_argument(
        "--bold",
        default="interval",
        help="bold marks a cell whose difference interval lies above "
        "0 (interval, default) or whose mean is above the base's (mean, the paper's convention)",
    )
    from coopac import plugins

    plugins.add_flag(p)
    p.set_defaults(handler=cmd_report)


def cmd_report(args) -> int:
    if (args.runs is None) == (args.storage is None):
        raise UserError("give the runs' root or --storage URI (one of them)")
    if args.storage is None:
        return _report(args, args.runs)
    from coopac import mirror

    with mirror.rows_view(args.storage) as (_, rows):
        return _report(args, rows)


def _report(args, runs: str) -> int:
    written = make_report(
        runs, args.out, args.reps, args.min_seeds, args.normalise, args.bold, args.interval, args.imports or ()
    )
    table1 = written.get("table1.md")
    if table1:
        print(open(table1).read())
    print("written: " + ", ".join(sorted(written.values())))
    return 0
