"""``coopac report RUNS_DIR``: the paper's tables, rliable aggregates and learning curves from run directories.

Definitions (written into every report):
  * final return of a seed: the mean of its evaluations in the last 10% of its training budget (the last
    100k of 1M steps, spec A23), i.e. ``step > steps - window``;
  * table cell: mean +- std of the *pooled* evaluations in that window over all seeds (population std, as
    spec A23 reads the paper's "standard deviation of these rewards"); the CSV also has the std over seeds of
    the per-seed final returns;
  * a run still going is reported on the evaluations it has, marked with ``*`` (its window is the last 10%
    of the steps it has reached);
  * difference of a coop cell to its base: mean over seeds of the final returns minus the base's, with a 95%
    percentile-bootstrap interval (the seeds of each cell resampled independently, 2000 times, fixed seed),
    and the probability of improvement P(X > Y) per env (rliable); only where both cells have at least
    ``--min-seeds`` seeds. **Bold** marks a coop cell whose interval lies above 0 (``--bold mean``: whose
    mean is above the base's, the paper's convention);
  * normalised score (for the aggregates), ``--normalise``: ``base`` (default) (x - random) / (base -
    random) per (env, method) task, random = the env's uniform-random-policy return (``coopac.stats``), base
    = the mean final return of that task's base method, so the base scores 1 and a score depends on its
    own task's runs only; ``minmax`` (x - min) / (max - min) over the env's runs in the report; ``none``;
  * aggregates (IQM with 95% stratified-bootstrap intervals, probability of improvement of each coop
    variant over its base, performance profiles; rliable) use only cells with at least ``--min-seeds``
    seeds (default 3: the bootstrap resamples seeds), and are left out, saying why, where none has.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import warnings
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from coopac import paper, rundir, stats
from coopac.config import RECORDED_BEFORE_FIELD, Config
from coopac.errors import UserError
from coopac.methods.constants import env_family
from coopac.train import final_window

VARIANT_NAMES = {
    "none": "{X}",
    "I": "Our {X} (I)",
    "II": "Our {X} (II)",
    "actor": "Our Actor ({X})",
    "critic": "Our Critic ({X})",
}


def title(algo: str) -> str:
    """A method's display name, from its registration (``Method.title``); the algo itself if unknown here."""
    from coopac import methods

    try:
        return methods.get(algo).title
    except KeyError:
        return algo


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
    error: str = ""  # why the run is left out of every table, figure and aggregate
    settings: dict = field(default_factory=dict)  # the config keys that define the experiment (SETTING_KEYS)
    tag: str = ""  # what sets this run's experiment apart from the others of its method (label_settings)
    coop_tag: str = ""  # likewise among the collaborative-loss settings of its variant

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

    @property
    def key(self) -> tuple:
        """The cell this run belongs to: one configuration, differing from its cell-mates only in the seed."""
        return (self.env, self.algo, self.coop, self.pairs, self.tag, self.coop_tag)

    @property
    def base_key(self) -> tuple:
        """The cell of the base method run with the same non-coop settings."""
        return (self.env, self.algo, "none", None, self.tag, "")


# Config keys that do not change what is measured: where a run is written, how its seeds are batched (the
# same numbers, tested) and how often it checkpoints. Every other key defines the experiment.
NOT_SETTINGS = ("env", "algo", "seeds", "out", "seed_batching", "checkpoint_every", "imports", "preset")
# The collaborative-loss keys: they tell variants of one base method apart and mean nothing for coop none.
COOP_SETTINGS = ("coop", "pairs", "coop_reduction", "value_net", "value_hidden")
SETTING_NAMES = {
    "batch_size": "batch",
    "lr_actor": "lr actor",
    "lr_critic": "lr critic",
    "method_args": "args",
    "actor_delay": "actor delay",
    "target_period": "target period",
    "eval_every": "eval every",
}


def settings_of(cfg: dict) -> dict:
    """A recorded config's experiment-defining keys, a key it lacks (added to coopac since) at the value that
    run computed, so that old and new records of one experiment compare equal."""
    full = {**Config().to_dict(), **RECORDED_BEFORE_FIELD, **cfg}
    return {k: v for k, v in full.items() if k not in NOT_SETTINGS}


def _setting_text(key: str, value) -> str:
    if value is None:
        value = "default"
    elif isinstance(value, list):
        value = "-".join(map(str, value))
    elif isinstance(value, dict):
        value = ",".join(f"{k}={v}" for k, v in sorted(value.items())) or "default"
    return f"{SETTING_NAMES.get(key, key)} {value}"


def _differing(runs: list[Run], keys) -> list[str]:
    values = defaultdict(set)
    for r in runs:
        for k in keys:
            values[k].add(repr(r.settings.get(k)))
    return sorted(k for k, v in values.items() if len(v) > 1)


def label_settings(runs: list[Run]) -> None:
    """Set each run's ``tag`` (and ``coop_tag``) from the settings in which the runs of its method differ, so
    that runs of different configurations land in different cells ("TD3 [hidden 400-300, batch 100]") and a
    variant is compared only with the base method run the same way. Seeds and output paths never differ."""
    by_algo = defaultdict(list)
    for r in runs:
        by_algo[r.algo].append(r)
    for members in by_algo.values():
        plain = sorted({k for r in members for k in r.settings} - set(COOP_SETTINGS))
        differing = _differing(members, plain)
        for r in members:
            r.tag = ", ".join(_setting_text(k, r.settings.get(k)) for k in differing)
        variants = defaultdict(list)
        for r in members:
            if r.coop != "none":
                variants[(r.coop, r.pairs, r.tag)].append(r)
        for same in variants.values():
            extra = [k for k in _differing(same, COOP_SETTINGS) if k not in ("coop", "pairs")]
            for r in same:
                r.coop_tag = ", ".join(_setting_text(k, r.settings.get(k)) for k in extra)


def scan(root: str, skipped: list | None = None) -> list[Run]:
    """Every usable seed directory below ``root`` that has a config.json (metrics may be partial). What is
    left out is appended to ``skipped`` as (path, reason): unreadable configs, finished runs without metrics
    (damaged), rows that are not evaluations of the run (unreadable, off the run's evaluation grid, out of
    order), runs with a non-finite evaluation return, and a second copy of a (configuration, seed)."""
    if not os.path.isdir(root):
        raise UserError(f"{root!r} is not a directory")
    skipped = [] if skipped is None else skipped
    runs = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in ("checkpoint", "tb", "replay"))
        if "config.json" not in filenames:
            continue
        try:
            record = rundir.read_json(os.path.join(dirpath, "config.json"))
            cfg = record["config"]
            run = Run(
                dirpath,
                cfg["env"],
                cfg["algo"],
                cfg["coop"],
                cfg.get("pairs"),
                int(record["seed"]),
                int(cfg["steps"]),
                int(cfg["eval_every"]),
                settings=settings_of(cfg),
            )
            if run.eval_every < 1 or run.steps < 1:
                raise ValueError
        except (UserError, KeyError, TypeError, ValueError):
            skipped.append((os.path.join(dirpath, "config.json"), "unreadable config.json; run left out"))
            continue
        run.done = os.path.exists(os.path.join(dirpath, "done.json"))
        metrics_path = os.path.join(dirpath, "metrics.csv")
        if not os.path.exists(metrics_path):
            if run.done:
                skipped.append((metrics_path, "missing although the run finished (done.json): damaged; run left out"))
                continue
            skipped.append((metrics_path, "missing: the run has no evaluations yet"))
        bad, non_finite = [], []
        for line, row in enumerate(rundir.read_csv(metrics_path), start=2):
            try:
                step, ret = int(row["step"]), float(row["return_mean"])
            except (KeyError, TypeError, ValueError):
                bad.append(f"line {line}: unreadable")  # a torn last line is already dropped by read_csv
                continue
            if None in row or not (0 < step <= run.steps) or (step % run.eval_every and step != run.steps):
                bad.append(f"line {line}: step {step} is not on the run's evaluation grid")
                continue
            if run.evals and step <= run.evals[-1][0]:
                bad.append(f"line {line}: step {step} does not follow step {run.evals[-1][0]}")
                continue
            if not np.isfinite(ret):
                non_finite.append(step)
            run.evals.append((step, ret))
        if bad:
            skipped.append((metrics_path, f"{len(bad)} row(s) ignored ({'; '.join(bad[:3])})"))
        if non_finite:
            run.error = f"non-finite return_mean at step {', '.join(map(str, non_finite[:3]))}; run left out"
            skipped.append((metrics_path, run.error))
            continue
        runs.append(run)
    label_settings(runs)
    unique, seen = [], {}
    for r in runs:  # os.walk order is sorted, so the first copy kept is the same every time
        first = seen.setdefault(r.key + (r.seed,), r)
        if first is not r:
            skipped.append((r.path, f"duplicate of {first.path} (same configuration and seed {r.seed}); counted once"))
            continue
        unique.append(r)
    return unique


# -- tables -------------------------------------------------------------------------------------------
@dataclass
class Cell:
    mean: float
    std: float
    seed_std: float
    seeds: int
    partial: bool
    evals: int = 0  # evaluations pooled

    def text(self) -> str:
        if not np.isfinite(self.mean):
            return "—"
        spread = " (1 evaluation)" if self.evals == 1 else f" ± {self.std:.2f}"
        return f"{self.mean:.2f}{spread}" + ("*" if self.partial else "")


def cell(runs: list[Run]) -> Cell | None:
    runs = [r for r in runs if r.window_values()]
    if not runs:
        return None
    pooled = np.concatenate([r.window_values() for r in runs])
    finals = np.array([r.final for r in runs])
    return Cell(
        float(pooled.mean()),
        float(pooled.std()),
        float(finals.std()),
        len(runs),
        any(r.partial for r in runs),
        len(pooled),
    )


def group(runs: list[Run]) -> dict:
    """{cell key (Run.key): runs}: one configuration per cell."""
    out = defaultdict(list)
    for r in runs:
        out[r.key].append(r)
    return out


def variant_name(algo: str, coop: str, pairs: int | None = None, tag: str = "", coop_tag: str = "") -> str:
    """ "Our DARC (II)", with the pair count and the settings that set the run apart, e.g. "TD3 [batch 100]"."""
    name = VARIANT_NAMES.get(coop, "{X} " + coop).format(X=title(algo))
    name += "" if pairs is None else f" n={pairs}"
    extra = ", ".join(t for t in (tag, coop_tag) if t)
    return name + (f" [{extra}]" if extra else "")


@dataclass
class Row:
    """One row of a table: a method variant in one configuration, with its cells per env."""

    name: str
    algo: str
    coop: str
    cells: dict  # env -> Cell
    better: dict  # env -> bold?
    diffs: dict  # env -> Difference to the base method run the same way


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


@dataclass
class Difference:
    """A coop cell against its base: mean over seeds of the final returns minus the base's."""

    diff: float
    lo: float | None  # 95% bootstrap interval; None below --min-seeds
    hi: float | None
    seeds: int
    base_seeds: int
    poi: tuple[float, float, float] | None = None  # P(X > Y) and its interval, per env

    def text(self) -> str:
        n = f"n = {self.seeds} vs {self.base_seeds}"
        if self.lo is None:
            return f"{self.diff:+.2f} ({n}; no interval below --min-seeds)"
        poi = "" if self.poi is None else f"; P(X>Y) {self.poi[0]:.2f} [{self.poi[1]:.2f}, {self.poi[2]:.2f}]"
        return f"{self.diff:+.2f} [{self.lo:+.2f}, {self.hi:+.2f}] ({n}{poi})"


def seed_finals(runs: list[Run]) -> list[float]:
    return [r.final for r in sorted(runs, key=lambda r: r.seed) if r.window_values()]


def difference(runs: list[Run], base_runs: list[Run], min_seeds: int, reps: int) -> Difference | None:
    x, y = seed_finals(runs), seed_finals(base_runs)
    if not x or not y:
        return None
    if min(len(x), len(y)) < min_seeds:
        return Difference(float(np.mean(x) - np.mean(y)), None, None, len(x), len(y))
    d = Difference(*stats.bootstrap_difference(x, y, reps=reps), len(x), len(y))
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


def _table(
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
    envs = sorted(
        {r.env for r in runs}, key=lambda e: (paper.ENVS.index(env_family(e)) if env_family(e) in paper.ENVS else 99, e)
    )
    from coopac.methods import ALGOS  # the paper's order, then any registered method

    algos = [a for a in ALGOS if any(r.algo == a for r in runs)] + sorted({r.algo for r in runs} - set(ALGOS))
    rows = []
    for algo in algos:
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
    for env, c in cells.items():
        base_runs = groups.get((env, algo, base_variant, None, tag, ""), [])
        mine = groups[(env, algo, v, pairs, tag, coop_tag)]
        d = None if is_base else difference(mine, base_runs, min_seeds, reps)
        if d is not None:
            diffs[env] = d
        if bold == "mean":
            base = cell(base_runs)
            better[env] = not is_base and base is not None and c.mean > base.mean
        else:
            better[env] = d is not None and d.lo is not None and d.lo > 0
    return Row(variant_name(algo, v, pairs, tag, coop_tag), algo, v, cells, better, diffs)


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


BOLD_CAPTIONS = {
    "interval": "**bold** = the 95% bootstrap interval of the difference to the base method lies above 0",
    "mean": "**bold** = mean above the base method's (the paper's convention; no statement of significance)",
}


def render(
    rows, envs, title: str, runs: list[Run], fmt: str, with_paper: bool, bold: str = "interval", min_seeds: int = 3
) -> str:
    paper_ok = with_paper and all(r.steps == 1_000_000 for r in runs)
    header = ["Method"] + [e for e in envs]
    lines = []
    if fmt == "md":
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
    if fmt == "tex":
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
                text = f"{c.mean:.2f}{spread}" + ("$^*$" if c.partial else "")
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
    raise ValueError(fmt)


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
            diff = ["", "", "", ""] if d is None else [repr(d.diff), opt(d.lo), opt(d.hi), d.base_seeds]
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
                    int(c.partial),
                    int(row.better.get(env, False)),
                    *diff,
                    *poi,
                    "" if ref is None else ref[0],
                    "" if ref is None else ref[1],
                ]
            )
    return buf.getvalue()


# -- rliable aggregates -----------------------------------------------------------------------------------
def normalised_finals(runs: list[Run], mode: str = "base", min_seeds: int = 1) -> tuple[dict, dict, list]:
    """({(env, algo, coop): per-seed normalised final returns (sorted by seed)}, references, cells left out
    for having fewer than ``min_seeds`` seeds). See ``coopac.stats.normalise`` for ``mode``."""
    finals = defaultdict(list)
    for r in runs:  # a task is a method in one configuration: the tag joins the algo, the coop tag the variant
        if r.window_values() and r.pairs is None:
            algo = r.algo + (f" [{r.tag}]" if r.tag else "")
            coop = r.coop + (f" [{r.coop_tag}]" if r.coop_tag else "")
            finals[(r.env, algo, coop)].append((r.seed, r.final))
    raw = {k: [v for _, v in sorted(vs)] for k, vs in finals.items()}
    norm, refs = stats.normalise(raw, mode)
    few = sorted(k for k, v in norm.items() if len(v) < min_seeds)
    return {k: v for k, v in norm.items() if k not in few}, refs, few


def score_matrix(norm: dict, coop: str, tasks: list[tuple[str, str]]) -> np.ndarray | None:
    """[runs, tasks] for one coop variant over the (env, algo) tasks; runs truncated to the common count."""
    cols = [norm.get((env, algo, coop)) for env, algo in tasks]
    if not cols or any(c is None for c in cols):  # no task, or a task this variant lacks
        return None
    n = min(len(c) for c in cols)
    return np.stack([c[:n] for c in cols], axis=1)


def aggregates(runs: list[Run], reps: int = 2000, seed: int = 0, min_seeds: int = 3, normalise: str = "base") -> dict:
    """IQM per coop variant, probability of improvement over the base, performance profiles (rliable), on the
    normalised final returns of the cells with at least ``min_seeds`` seeds; ``left_out`` lists the others."""
    norm, refs, few = normalised_finals(runs, normalise, min_seeds)
    coops = sorted({k[2] for k in norm}, key=lambda c: list(VARIANT_NAMES).index(c) if c in VARIANT_NAMES else 9)
    base_tasks = sorted({(k[0], k[1]) for k in norm if k[2] == "none"})
    result = {
        "iqm": {},
        "poi": {},
        "tasks": base_tasks,
        "profiles": {},
        "references": refs,
        "left_out": few,
        "normalise": normalise,
        "min_seeds": min_seeds,
    }
    matrices = {}
    for coop in coops:
        tasks = base_tasks if coop == "none" else sorted({(k[0], k[1]) for k in norm if k[2] == coop})
        m = score_matrix(norm, coop, tasks)
        if m is not None and m.size:
            matrices[coop] = m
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
            pairs, lambda x, y: np.array([metrics.probability_of_improvement(x, y)]), reps=reps, random_state=rng
        )
        for name in pairs:
            result["poi"][name] = (float(point[name][0]), float(interval[name][0][0]), float(interval[name][1][0]))
    taus = profile_taus(matrices)
    profiles, bands = rly.create_performance_profile(matrices, taus, reps=min(reps, 500))
    result["profiles"] = {"taus": taus, "curves": profiles, "bands": bands}
    return result


def profile_taus(matrices: dict, points: int = 101) -> np.ndarray:
    """The thresholds of a performance profile: from below the lowest score to above the highest (and at least
    [0, 1]), so that a variant scoring above its base (1 with ``--normalise base``) is in the picture."""
    scores = np.concatenate([np.ravel(m) for m in matrices.values()])
    lo, hi = min(0.0, float(scores.min())), max(1.0, float(scores.max()))
    margin = 0.05 * (hi - lo)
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
        f"**Aggregates** over (env, base method) tasks; final returns {NORMALISE_TEXT[agg['normalise']]}; "
        "95% stratified-bootstrap intervals (rliable).",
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
    lines += ["| variant | IQM | 95% CI |", "|---|---|---|"]
    for coop, (p, lo, hi) in agg["iqm"].items():
        lines.append(f"| {coop} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    if agg["poi"]:
        lines += ["", "| probability of improvement | P(X > Y) | 95% CI |", "|---|---|---|"]
        for name, (p, lo, hi) in agg["poi"].items():
            lines.append(f"| {name} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    return "\n".join(lines) + "\n"


def no_aggregates_reason(runs: list[Run], min_seeds: int) -> str:
    most = max((len(v) for v in group([r for r in runs if r.window_values() and r.pairs is None]).values()), default=0)
    return (
        f"Aggregates (IQM, probability of improvement, performance profiles) are left out: they need at least "
        f"{min_seeds} seeds in a cell (the bootstrap resamples seeds), and the most this report has is "
        f"{most} (`--min-seeds` sets the minimum).\n"
    )


# -- figures ------------------------------------------------------------------------------------------
def learning_curves(runs: list[Run], path: str, algo: str) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [r for r in runs if r.algo == algo and r.evals]
    envs = sorted({r.env for r in mine})
    if not envs:
        return False

    def order(label):  # by configuration, the base method first, then the variants in the paper's order
        coop, pairs, tag, coop_tag = label
        return (
            tag,
            list(VARIANT_NAMES).index(coop) if coop in VARIANT_NAMES else len(VARIANT_NAMES),
            pairs or 0,
            coop,
            coop_tag,
        )

    def label_of(r):
        return (r.coop, r.pairs, r.tag, r.coop_tag)

    # one colour per variant in every panel, so a variant missing from one env does not shift the others
    colours = {label: f"C{k % 10}" for k, label in enumerate(sorted({label_of(r) for r in mine}, key=order))}
    published = False
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
    for ax, env in zip(axes[0], envs):
        by_label = defaultdict(list)
        for r in mine:
            if r.env == env:
                by_label[label_of(r)].append(r)
        for label, members in sorted(by_label.items(), key=lambda kv: order(kv[0])):
            coop = label[0]
            steps = sorted(set.intersection(*[{s for s, _ in r.evals} for r in members]))
            if not steps:
                continue
            curves = np.array([[dict(r.evals)[s] for s in steps] for r in members])
            mean, lo, hi = stats.bootstrap_mean_band(curves)
            name = variant_name(algo, *label)
            seeds = f"{len(members)} seed" + ("s" if len(members) > 1 else "")
            (line,) = ax.plot(steps, mean, label=f"{name} ({seeds})", color=colours[label])
            if len(members) > 1:
                ax.fill_between(steps, lo, hi, alpha=0.2, color=line.get_color())
            budget = max(r.steps for r in members)
            for step, ref_mean, ref_std, text in paper.curve_points(algo, coop, env_family(env), budget):
                published = True
                ax.errorbar(
                    [step],
                    [ref_mean],
                    yerr=[ref_std],
                    fmt="s",
                    ms=4,
                    capsize=3,
                    color=line.get_color(),
                    markerfacecolor="white",
                    label=f"{name}: {text}",
                )
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    squares = "\nsquares: published mean ± std" if published else ""
    fig.suptitle(f"{title(algo)}: mean over seeds; band: 95% bootstrap interval of the mean{squares}", fontsize=8)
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

    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    taus, bands = agg["profiles"]["taus"], agg["profiles"].get("bands", {})
    for coop, curve in agg["profiles"]["curves"].items():
        (line,) = ax.plot(taus, curve, label=VARIANT_NAMES.get(coop, coop).format(X="X"))
        if coop in bands:
            ax.fill_between(taus, bands[coop][0], bands[coop][1], alpha=0.2, color=line.get_color())
    if agg["normalise"] == "base":
        ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    ax.set_title("Performance profiles (band: 95% stratified-bootstrap interval)", fontsize=8)
    xlabel = {
        "base": "score τ (random policy 0, base method 1)",
        "minmax": "score τ (min-max per env)",
        "none": "final return τ",
    }
    ax.set_xlabel(xlabel.get(agg["normalise"], "score τ"))
    ax.set_ylabel("fraction of runs with score > τ")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# -- command --------------------------------------------------------------------------------------------
def make_report(
    root: str, out: str, reps: int = 2000, min_seeds: int = 3, normalise: str = "base", bold: str = "interval"
) -> dict:
    """Write report.md, the tables (md, tex, csv), aggregates and figures for the runs below ``root``."""
    if not isinstance(reps, int) or reps < 1:
        raise UserError(f"--reps must be a positive integer, got {reps}")
    if not isinstance(min_seeds, int) or min_seeds < 1:
        raise UserError(f"--min-seeds must be a positive integer, got {min_seeds}")
    if normalise not in stats.NORMALISATIONS:
        raise UserError(f"unknown --normalise {normalise!r}; choose one of {', '.join(stats.NORMALISATIONS)}")
    if bold not in BOLD_CAPTIONS:
        raise UserError(f"unknown --bold {bold!r}; choose one of {', '.join(BOLD_CAPTIONS)}")
    skipped: list = []
    runs = scan(root, skipped)
    if not runs:
        raise UserError(f"no run directories (with config.json) below {root!r}")
    rundir.check_out_dir(out)
    os.makedirs(out, exist_ok=True)
    written = {}
    parts = [f"# coopac report: {root}\n", __doc__.split("\n\n", 1)[1], ""]
    most_seeds = max(len(v) for v in group(runs).values())
    if most_seeds == 1:
        parts += [
            "**Single runs.** Every cell of this report holds one seed: the tables and curves show single "
            "runs and support no claim that one method is better than another (differences carry no "
            "interval, nothing is bold, and no aggregates are computed from one seed).\n",
            "",
        ]
    for name, variants, title in (
        ("table1", ("none", "I", "II"), "Table 1 (final return)"),
        ("table2", ("I", "actor", "critic"), "Table 2 (ablations, Implementation I)"),
    ):
        rows, envs = _table(runs, variants, variants[0], min_seeds=min_seeds, bold=bold, reps=reps)
        if not rows:
            continue
        md = render(rows, envs, title, runs, "md", with_paper=True, bold=bold, min_seeds=min_seeds)
        tex = render(rows, envs, title, runs, "tex", False, bold=bold, min_seeds=min_seeds)
        for ext, text in (("md", md), ("tex", tex), ("csv", table_csv(rows))):
            path = os.path.join(out, f"{name}.{ext}")
            rundir.atomic_write_text(path, text)
            written[f"{name}.{ext}"] = path
        parts += [md, ""]
    agg = None
    try:
        with warnings.catch_warnings():  # rliable hands arch a RandomState, which arch now deprecates
            warnings.simplefilter("ignore", FutureWarning)
            agg = aggregates(runs, reps=reps, min_seeds=min_seeds, normalise=normalise)
    except ImportError:
        parts.append("(aggregates need rliable: pip install 'coopac[report]')\n")
    if agg is not None and agg["iqm"]:
        md = aggregates_markdown(agg)
        parts += [md, ""]
        rundir.atomic_write_text(os.path.join(out, "aggregates.md"), md)
        rows = [["kind", "name", "point", "ci_low", "ci_high"]]
        rows += [["iqm", k, *v] for k, v in agg["iqm"].items()] + [["poi", k, *v] for k, v in agg["poi"].items()]
        rundir.atomic_write_text(
            os.path.join(out, "aggregates.csv"), "\n".join(",".join(map(str, r)) for r in rows) + "\n"
        )
        if profile_plot(agg, os.path.join(out, "profiles.png")):
            parts.append("![performance profiles](profiles.png)\n")
            written["profiles.png"] = os.path.join(out, "profiles.png")
    elif agg is not None:
        parts += [no_aggregates_reason(runs, min_seeds), ""]
    for algo in sorted({r.algo for r in runs}):
        path = os.path.join(out, f"curves_{algo}.png")
        if learning_curves(runs, path, algo):
            parts.append(f"![{algo} learning curves](curves_{algo}.png)\n")
            written[os.path.basename(path)] = path
    if skipped:
        parts += ["**Skipped**:", ""] + [f"- `{path}`: {reason}" for path, reason in skipped] + [""]
    rundir.atomic_write_text(os.path.join(out, "report.md"), "\n".join(parts))
    written["report.md"] = os.path.join(out, "report.md")
    return written


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report",
        help="tables (paper's Table 1/2 shape), rliable aggregates and curves",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", help="root of the run directories (e.g. runs/)")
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
        "--bold",
        default="interval",
        help="bold marks a cell whose difference interval lies above "
        "0 (interval, default) or whose mean is above the base's (mean, the paper's convention)",
    )
    p.set_defaults(handler=cmd_report)


def cmd_report(args) -> int:
    written = make_report(args.runs, args.out, args.reps, args.min_seeds, args.normalise, args.bold)
    table = written.get("table1.md")
    if table:
        print(open(table).read())
    print("written: " + ", ".join(sorted(written.values())))
    return 0
