"""``coopac report RUNS_DIR``: the paper's tables, rliable aggregates and learning curves from run directories.

Definitions (written into every report):
  * final return of a seed: the mean of its evaluations in the last 10% of its training budget (the last
    100k of 1M steps, spec A23), i.e. ``step > steps - window``;
  * table cell: mean +- std of the *pooled* evaluations in that window over all seeds (population std, as
    spec A23 reads the paper's "standard deviation of these rewards"); the CSV also has the std over seeds of
    the per-seed final returns;
  * a run still going is reported on the evaluations it has, marked with ``*`` (its window is the last 10%
    of the steps it has reached);
  * normalised score (for the aggregates): per environment, (x - min) / (max - min) over the final returns
    of every run in the report, so 0 and 1 are the worst and best runs of this report;
  * IQM with 95% stratified-bootstrap intervals (rliable), probability of improvement of each coop variant
    over its base method with its interval, and performance profiles over the normalised scores.
"""
from __future__ import annotations

import argparse
import csv
import io
import os
import warnings
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from coopac import paper, rundir
from coopac.errors import UserError
from coopac.methods.constants import env_family
from coopac.train import final_window

VARIANT_NAMES = {"none": "{X}", "I": "Our {X} (I)", "II": "Our {X} (II)", "actor": "Our Actor ({X})",
                 "critic": "Our Critic ({X})"}
TITLES = {"td3": "TD3", "cal": "CAL", "darc": "DARC", "sd3": "SD3", "gd3": "GD3", "sw": "SW", "mc": "MC",
          "nstep": "N-Step", "osq": "OSQ", "pc": "PC"}


@dataclass
class Run:
    path: str
    env: str
    algo: str
    coop: str
    pairs: int | None
    seed: int
    steps: int
    eval_every: int
    evals: list[tuple[int, float]] = field(default_factory=list)
    done: bool = False

    @property
    def reached(self) -> int:
        return self.evals[-1][0] if self.evals else 0

    @property
    def partial(self) -> bool:
        return not self.done or self.reached < self.steps

    def window_values(self) -> list[float]:
        horizon = self.steps if not self.partial else self.reached
        window = final_window(horizon, self.eval_every)
        return [r for s, r in self.evals if s > horizon - window]

    @property
    def final(self) -> float:
        values = self.window_values()
        return float(np.mean(values)) if values else float("nan")

    @property
    def label(self) -> str:
        return rundir.method_label(self.algo, self.coop, self.pairs)


def scan(root: str) -> list[Run]:
    """Every seed directory below ``root`` that has a config.json (metrics may be missing or partial)."""
    if not os.path.isdir(root):
        raise UserError(f"{root!r} is not a directory")
    runs = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in ("checkpoint", "tb", "replay"))
        if "config.json" not in filenames:
            continue
        try:
            record = rundir.read_json(os.path.join(dirpath, "config.json"))
            cfg = record["config"]
            run = Run(dirpath, cfg["env"], cfg["algo"], cfg["coop"], cfg.get("pairs"), int(record["seed"]),
                      int(cfg["steps"]), int(cfg["eval_every"]))
        except (UserError, KeyError, TypeError, ValueError):
            warnings.warn(f"skipping {dirpath}: unreadable config.json")
            continue
        for row in rundir.read_csv(os.path.join(dirpath, "metrics.csv")):
            try:
                run.evals.append((int(row["step"]), float(row["return_mean"])))
            except (KeyError, TypeError, ValueError):
                continue  # a torn last line of a run that is still writing
        run.done = os.path.exists(os.path.join(dirpath, "done.json"))
        runs.append(run)
    return runs


# -- tables -------------------------------------------------------------------------------------------
@dataclass
class Cell:
    mean: float
    std: float
    seed_std: float
    seeds: int
    partial: bool

    def text(self) -> str:
        if not np.isfinite(self.mean):
            return "—"
        return f"{self.mean:.2f} ± {self.std:.2f}" + ("*" if self.partial else "")


def cell(runs: list[Run]) -> Cell | None:
    runs = [r for r in runs if r.window_values()]
    if not runs:
        return None
    pooled = np.concatenate([r.window_values() for r in runs])
    finals = np.array([r.final for r in runs])
    return Cell(float(pooled.mean()), float(pooled.std()), float(finals.std()), len(runs), any(r.partial for r in runs))


def group(runs: list[Run]) -> dict:
    out = defaultdict(list)
    for r in runs:
        out[(r.env, r.algo, r.coop, r.pairs)].append(r)
    return out


def _table(runs: list[Run], variants: tuple[str, ...], base_variant: str):
    """Rows (title, algo, coop, {env: Cell}, {env: better-than-base}), env order."""
    groups = group(runs)
    envs = sorted({r.env for r in runs}, key=lambda e: (paper.ENVS.index(env_family(e)) if env_family(e) in paper.ENVS else 99, e))
    algos = [a for a in TITLES if any(r.algo == a for r in runs)] + sorted({r.algo for r in runs} - set(TITLES))
    rows = []
    for algo in algos:
        present = [v for v in variants if any(k[1] == algo and k[2] == v for k in groups)]
        if not present or (variants[0] != "none" and len(present) < 2):
            continue
        for v in variants:
            for pairs in sorted({k[3] for k in groups if k[1:3] == (algo, v)}, key=lambda x: -1 if x is None else x):
                cells = {}
                for env in envs:
                    c = cell(groups.get((env, algo, v, pairs), []))
                    if c is not None:
                        cells[env] = c
                if not cells:
                    continue
                base = {env: cell(groups.get((env, algo, base_variant, None), [])) for env in envs}
                better = {env: (v, pairs) != (base_variant, None) and base[env] is not None
                          and c.mean > base[env].mean for env, c in cells.items()}
                name = VARIANT_NAMES[v].format(X=TITLES.get(algo, algo)) + ("" if pairs is None else f" n={pairs}")
                rows.append((name, algo, v, cells, better))
    return rows, envs


def budget_note(runs: list[Run]) -> str:
    budgets = sorted({r.steps for r in runs})
    text = ", ".join(f"{b:,}" for b in budgets)
    note = f"budget {text} env steps per run"
    if any(b < 1_000_000 for b in budgets):
        note += " (shorter than the paper's 1M: final-return window = last 10% of the budget)"
    partial = sum(r.partial for r in runs)
    if partial:
        note += f"; * = {partial} run(s) still going, reported on what they have"
    return note


def render(rows, envs, title: str, runs: list[Run], fmt: str, with_paper: bool) -> str:
    paper_ok = with_paper and all(r.steps == 1_000_000 for r in runs)
    header = ["Method"] + [e for e in envs]
    lines = []
    if fmt == "md":
        lines.append(f"**{title}** — {budget_note(runs)}. Cells: mean ± std of the pooled final-window "
                     "evaluations over seeds; **bold** = above the base method.")
        lines.append("")
        cols = header + ([f"paper {env_family(e)} (-v2)" for e in envs] if paper_ok else [])
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "---|" * len(cols))
        for name, algo, v, cells, better in rows:
            vals = [f"**{cells[e].text()}**" if better.get(e) else cells[e].text() if e in cells else "—" for e in envs]
            if paper_ok:
                for e in envs:
                    ref = paper.lookup(algo, v, env_family(e))
                    vals.append("—" if ref is None else f"{ref[0]:.2f} ± {ref[1]:.2f}" + (" ?" if ref[2] else ""))
            lines.append("| " + " | ".join([name] + vals) + " |")
        if paper_ok:
            lines.append("")
            lines.append("Paper columns: the seed paper's numbers on MuJoCo -v2 (mujoco-py); ours run Gymnasium -v5, "
                         "so they are a rough reference only. `?` = cell the spec marks uncertain.")
        return "\n".join(lines) + "\n"
    if fmt == "tex":
        lines.append("% " + title + " -- " + budget_note(runs))
        lines.append("\\begin{tabular}{l" + "c" * len(envs) + "}")
        lines.append("\\toprule")
        lines.append(" & ".join(["Method"] + envs) + " \\\\")
        lines.append("\\midrule")
        for name, algo, v, cells, better in rows:
            vals = []
            for e in envs:
                if e not in cells:
                    vals.append("--")
                    continue
                c = cells[e]
                text = f"{c.mean:.2f} $\\pm$ {c.std:.2f}" + ("$^*$" if c.partial else "")
                vals.append(f"\\textbf{{{text}}}" if better.get(e) else text)
            lines.append(" & ".join([name.replace("_", "\\_")] + vals) + " \\\\")
        lines.append("\\bottomrule")
        lines.append("\\end{tabular}")
        return "\n".join(lines) + "\n"
    raise ValueError(fmt)


def table_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "algo", "coop", "env", "mean", "std_pooled", "std_over_seed_finals", "seeds",
                "partial", "better_than_base", "paper_mean", "paper_std"])
    for name, algo, v, cells, better in rows:
        for env, c in cells.items():
            ref = paper.lookup(algo, v, env_family(env))
            w.writerow([name, algo, v, env, repr(c.mean), repr(c.std), repr(c.seed_std), c.seeds, int(c.partial),
                        int(better.get(env, False)), "" if ref is None else ref[0], "" if ref is None else ref[1]])
    return buf.getvalue()


# -- rliable aggregates -----------------------------------------------------------------------------------
def normalised_finals(runs: list[Run]) -> dict:
    """{(env, algo, coop): array of per-seed normalised final returns (sorted by seed)}."""
    finals = defaultdict(list)
    for r in runs:
        if r.window_values() and r.pairs is None:
            finals[(r.env, r.algo, r.coop)].append((r.seed, r.final))
    by_env = defaultdict(list)
    for (env, _, _), values in finals.items():
        by_env[env].extend(v for _, v in values)
    out = {}
    for key, values in finals.items():
        lo, hi = min(by_env[key[0]]), max(by_env[key[0]])
        scale = hi - lo if hi > lo else 1.0
        out[key] = np.array([(v - lo) / scale for _, v in sorted(values)])
    return out


def score_matrix(norm: dict, coop: str, tasks: list[tuple[str, str]]) -> np.ndarray | None:
    """[runs, tasks] for one coop variant over the (env, algo) tasks; runs truncated to the common count."""
    cols = [norm.get((env, algo, coop)) for env, algo in tasks]
    if not cols or any(c is None for c in cols):  # no task, or a task this variant lacks
        return None
    n = min(len(c) for c in cols)
    return np.stack([c[:n] for c in cols], axis=1)


def aggregates(runs: list[Run], reps: int = 2000, seed: int = 0) -> dict:
    from rliable import library as rly
    from rliable import metrics

    norm = normalised_finals(runs)
    coops = sorted({k[2] for k in norm}, key=lambda c: list(VARIANT_NAMES).index(c) if c in VARIANT_NAMES else 9)
    base_tasks = sorted({(k[0], k[1]) for k in norm if k[2] == "none"})
    result = {"iqm": {}, "poi": {}, "tasks": base_tasks, "profiles": {}}
    matrices = {}
    for coop in coops:
        tasks = base_tasks if coop == "none" else sorted({(k[0], k[1]) for k in norm if k[2] == coop})
        m = score_matrix(norm, coop, tasks)
        if m is not None and m.size:
            matrices[coop] = m
    if not matrices:
        return result
    rng = np.random.RandomState(seed)
    point, interval = rly.get_interval_estimates(matrices, lambda x: np.array([metrics.aggregate_iqm(x)]),
                                                 reps=reps, random_state=rng)
    for coop in matrices:
        result["iqm"][coop] = (float(point[coop][0]), float(interval[coop][0][0]), float(interval[coop][1][0]))
    pairs = {}
    for coop in matrices:
        if coop == "none":
            continue
        tasks = [t for t in sorted({(k[0], k[1]) for k in norm if k[2] == coop}) if (t[0], t[1], "none") in norm]
        x, y = score_matrix(norm, coop, tasks), score_matrix(norm, "none", tasks)
        if x is None or y is None:
            continue
        n = min(len(x), len(y))
        pairs[f"{coop} > none"] = [x[:n], y[:n]]
    if pairs:
        point, interval = rly.get_interval_estimates(
            pairs, lambda x, y: np.array([metrics.probability_of_improvement(x, y)]), reps=reps, random_state=rng)
        for name in pairs:
            result["poi"][name] = (float(point[name][0]), float(interval[name][0][0]), float(interval[name][1][0]))
    taus = np.linspace(0.0, 1.0, 51)
    profiles, _ = rly.create_performance_profile(matrices, taus, reps=min(reps, 500))
    result["profiles"] = {"taus": taus, "curves": profiles}
    return result


def aggregates_markdown(agg: dict) -> str:
    lines = ["**Aggregates** over (env, base method) tasks, per-env min-max normalised final returns "
             "(0 = worst, 1 = best run of this report); 95% stratified-bootstrap intervals (rliable).", "",
             "| variant | IQM | 95% CI |", "|---|---|---|"]
    for coop, (p, lo, hi) in agg["iqm"].items():
        lines.append(f"| {coop} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    if agg["poi"]:
        lines += ["", "| probability of improvement | P(X > Y) | 95% CI |", "|---|---|---|"]
        for name, (p, lo, hi) in agg["poi"].items():
            lines.append(f"| {name} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    return "\n".join(lines) + "\n"


# -- figures ------------------------------------------------------------------------------------------
def learning_curves(runs: list[Run], path: str, algo: str) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [r for r in runs if r.algo == algo and r.evals]
    envs = sorted({r.env for r in mine})
    if not envs:
        return False
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
    for ax, env in zip(axes[0], envs):
        by_label = defaultdict(list)
        for r in mine:
            if r.env == env:
                by_label[(r.coop, r.pairs)].append(r)
        for (coop, pairs), members in sorted(by_label.items(), key=lambda kv: str(kv[0])):
            steps = sorted(set.intersection(*[{s for s, _ in r.evals} for r in members]))
            if not steps:
                continue
            curves = np.array([[dict(r.evals)[s] for s in steps] for r in members])
            mean, std = curves.mean(axis=0), curves.std(axis=0)
            name = VARIANT_NAMES.get(coop, coop).format(X=TITLES.get(algo, algo)) + ("" if pairs is None else f" n={pairs}")
            ax.plot(steps, mean, label=f"{name} ({len(members)} seeds)")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{TITLES.get(algo, algo)}: mean ± std over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def profile_plot(agg: dict, path: str) -> bool:
    if not agg.get("profiles"):
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    for coop, curve in agg["profiles"]["curves"].items():
        ax.plot(agg["profiles"]["taus"], curve, label=coop)
    ax.set_xlabel("normalised score τ")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# -- command --------------------------------------------------------------------------------------------
def make_report(root: str, out: str, reps: int = 2000) -> dict:
    runs = scan(root)
    if not runs:
        raise UserError(f"no run directories (with config.json) below {root!r}")
    os.makedirs(out, exist_ok=True)
    written = {}
    parts = [f"# coopac report: {root}\n", __doc__.split("\n\n", 1)[1], ""]
    for name, variants, title in (("table1", ("none", "I", "II"), "Table 1 (final return)"),
                                  ("table2", ("I", "actor", "critic"), "Table 2 (ablations, Implementation I)")):
        rows, envs = _table(runs, variants, variants[0])
        if not rows:
            continue
        md = render(rows, envs, title, runs, "md", with_paper=True)
        for ext, text in (("md", md), ("tex", render(rows, envs, title, runs, "tex", False)), ("csv", table_csv(rows))):
            path = os.path.join(out, f"{name}.{ext}")
            rundir.atomic_write_text(path, text)
            written[f"{name}.{ext}"] = path
        parts += [md, ""]
    try:
        with warnings.catch_warnings():  # rliable hands arch a RandomState, which arch now deprecates
            warnings.simplefilter("ignore", FutureWarning)
            agg = aggregates(runs, reps=reps)
    except ImportError:
        agg = None
        parts.append("(aggregates need rliable: pip install 'coopac[report]')\n")
    if agg and agg["iqm"]:
        md = aggregates_markdown(agg)
        parts += [md, ""]
        rundir.atomic_write_text(os.path.join(out, "aggregates.md"), md)
        rows = [["kind", "name", "point", "ci_low", "ci_high"]]
        rows += [["iqm", k, *v] for k, v in agg["iqm"].items()] + [["poi", k, *v] for k, v in agg["poi"].items()]
        rundir.atomic_write_text(os.path.join(out, "aggregates.csv"), "\n".join(",".join(map(str, r)) for r in rows) + "\n")
        if profile_plot(agg, os.path.join(out, "profiles.png")):
            parts.append("![performance profiles](profiles.png)\n")
            written["profiles.png"] = os.path.join(out, "profiles.png")
    for algo in sorted({r.algo for r in runs}):
        path = os.path.join(out, f"curves_{algo}.png")
        if learning_curves(runs, path, algo):
            parts.append(f"![{algo} learning curves](curves_{algo}.png)\n")
            written[os.path.basename(path)] = path
    rundir.atomic_write_text(os.path.join(out, "report.md"), "\n".join(parts))
    written["report.md"] = os.path.join(out, "report.md")
    return written


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="tables (paper's Table 1/2 shape), rliable aggregates and curves",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", help="root of the run directories (e.g. runs/)")
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap repetitions (default 2000)")
    p.set_defaults(handler=cmd_report)


def cmd_report(args) -> int:
    written = make_report(args.runs, args.out, args.reps)
    table = written.get("table1.md")
    if table:
        print(open(table).read())
    print("written: " + ", ".join(sorted(written.values())))
    return 0
