"""The runs below a report's root: their settings, their validated evaluations, what is left out and why."""

from __future__ import annotations

import os
import re
import warnings
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from coopac import plugins, rundir
from coopac.config import RECORDED_BEFORE_FIELD, Config
from coopac.errors import UserError


def title(algo: str) -> str:
    """A method's display name, from its registration (``Method.title``); the algo itself if unknown here."""
    from coopac import methods

    try:
        return methods.get(algo).title
    except KeyError:
        return algo


def variant_rank(coop: str) -> int:
    """Where a variant sorts: the registry's order (the base method, I, II, the ablations), then plugins'."""
    from coopac import coop as variants

    names = variants.names()
    return names.index(coop) if coop in names else len(names)


def variant_label(coop: str, base: str) -> str:
    """ "Our {base} (II)": the registered variant's label (``Variant.label``) for the method title ``base``."""
    from coopac import coop as variants

    try:
        return variants.get(coop).title(base)
    except ValueError:  # a plugin's variant that is not importable here
        return f"{base} {coop}"


def variant_name(algo: str, coop: str, pairs: int | None = None, tag: str = "", coop_tag: str = "") -> str:
    """ "Our DARC (II)", with the pair count and the settings that set the run apart, e.g. "TD3 [batch 100]"."""
    name = variant_label(coop, title(algo))
    name += "" if pairs is None else f" n={pairs}"
    extra = ", ".join(t for t in (tag, coop_tag) if t)
    return name + (f" [{extra}]" if extra else "")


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
    segments: list[dict] = field(default_factory=list)  # segments.jsonl, else one derived from config.json
    replaced: list[dict] = field(default_factory=list)  # replaced.json: rows a rerun from zero replaced

    @property
    def name(self) -> str:
        """Its variant's display name, e.g. "Our DARC (II)" or "TD3 [batch 100]"."""
        return variant_name(self.algo, self.coop, self.pairs, self.tag, self.coop_tag)

    @property
    def reached(self) -> int:
        return self.evals[-1][0] if self.evals else 0

    @property
    def partial(self) -> bool:
        return not self.done or self.reached < self.steps

    def window_values(self) -> list[float]:
        horizon = self.steps if not self.partial else self.reached
        window = rundir.final_window(horizon, self.eval_every)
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


def settings_of(cfg: dict, method: dict | None = None) -> dict:
    """A recorded config's experiment-defining keys at the values the run computed with, so that old and
    new records of one experiment compare equal: a key it lacks (added to coopac since) at the value that run
    used; the actor delay and the method constants as what they change from the method's defaults on the
    run's env (``None`` and ``{}`` where nothing), so that ``--actor-delay 2`` and TD3's default, or
    ``--method-arg lambda=0.1`` and DARC's HalfCheetah value, are one experiment. ``method`` is the record's
    ``method`` entry (the values the run resolved); a method this process does not know (a plugin not
    imported) is compared as recorded."""
    full = {**Config().to_dict(), **RECORDED_BEFORE_FIELD, **cfg}
    defaults = _method_defaults(full)
    if defaults is not None:
        delay, consts = defaults
        method = method or {}
        used = {**consts, **(full.get("method_args") or {}), **method.get("constants", {})}
        full["method_args"] = {k: v for k, v in used.items() if consts.get(k, object()) != v}
        effective = method.get("actor_delay", full.get("actor_delay") or delay)
        full["actor_delay"] = None if effective == delay else effective
    return {k: v for k, v in full.items() if k not in NOT_SETTINGS}


def _method_defaults(cfg: dict) -> tuple[int, dict] | None:
    """The method's own actor delay and constants on the run's env, from its registration; None where this
    process does not know the method."""
    from coopac import methods
    from coopac.methods.constants import resolve_method

    try:
        with warnings.catch_warnings():  # a missing per-env row was said when the run trained
            warnings.simplefilter("ignore")
            method, consts = resolve_method(methods.get(cfg["algo"]), cfg["env"])
    except (KeyError, ValueError, TypeError):
        return None
    return method.actor_delay, consts


def _setting_text(key: str, value) -> str:
    if value is None:
        value = "default"
    elif isinstance(value, list):
        value = "-".join(map(str, value))
    elif isinstance(value, dict):
        value = ",".join(f"{k}={v}" for k, v in sorted(value.items())) or "default"
    # a recorded value as the pages print it: no character of markup (a file's text), each such one as ?
    return re.sub(r"[^\w.+:/=, -]", "?", f"{SETTING_NAMES.get(key, key)} {value}")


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
        run = _read_run(dirpath, skipped)
        if run is not None and _read_evals(run, skipped):
            runs.append(run)
    label_settings(runs)
    return _one_copy(runs, skipped)


def _read_run(dirpath: str, skipped: list) -> Run | None:
    """The run of seed directory ``dirpath`` without its evaluations (config, segments, replacements), or None
    (said in ``skipped``) where its config.json is unreadable."""
    try:
        record = rundir.read_json(os.path.join(dirpath, "config.json"))
        cfg = record["config"]
        origin = record.get("env_origin") or {}
        env = cfg["env"] + (f" [{origin['module']}]" if origin.get("replaced") else "")  # not the built-in
        run = Run(
            dirpath,
            env,
            cfg["algo"],
            cfg["coop"],
            cfg.get("pairs"),
            int(record["seed"]),
            int(cfg["steps"]),
            int(cfg["eval_every"]),
            settings=settings_of(cfg, record.get("method")),
        )
        if run.eval_every < 1 or run.steps < 1:
            raise ValueError
    except (UserError, KeyError, TypeError, ValueError):
        skipped.append((os.path.join(dirpath, "config.json"), "unreadable config.json; run left out"))
        return None
    if not all(isinstance(x, str) for x in (cfg["env"], run.algo, run.coop)) or not (
        rundir.ENV_ID.fullmatch(cfg["env"]) and rundir.NAME.fullmatch(run.algo) and rundir.NAME.fullmatch(run.coop)
    ):  # what the tables and pages print: names only, never markup
        reason = f"env {cfg['env']!r}, method {run.algo!r} or variant {run.coop!r} is not a name; run left out"
        skipped.append((os.path.join(dirpath, "config.json"), reason))
        return None
    try:  # its plugins imported here (--import), never by the report: reading runs no code
        plugins.require(cfg.get("imports") or [], cfg["env"], dirpath)
    except UserError as exc:
        skipped.append((os.path.join(dirpath, "config.json"), f"{exc}; run left out"))
        return None
    run.done = os.path.exists(os.path.join(dirpath, "done.json"))
    run.segments = rundir.read_segments(dirpath) or [
        {"first_step": 0, "versions": record.get("versions", {}), "derived": True}
    ]
    if os.path.exists(os.path.join(dirpath, "replaced.json")):
        try:
            run.replaced = list(rundir.read_json(os.path.join(dirpath, "replaced.json"))["replacements"])
        except (UserError, KeyError, TypeError):
            skipped.append((os.path.join(dirpath, "replaced.json"), "unreadable; its disclosure left out"))
    return run


def _read_evals(run: Run, skipped: list) -> bool:
    """``run.evals`` from its metrics.csv, rows off its grid or out of order said in ``skipped``; False where
    the run is left out (finished without metrics, or a non-finite return)."""
    metrics_path = os.path.join(run.path, "metrics.csv")
    if not os.path.exists(metrics_path):
        if run.done:
            skipped.append((metrics_path, "missing although the run finished (done.json): damaged; run left out"))
            return False
        skipped.append((metrics_path, "missing: the run has no evaluations yet"))
    bad, non_finite = [], []
    try:
        rows = rundir.read_csv(metrics_path)
    except UserError as exc:  # not text, or not a CSV log: damaged, or not coopac's
        run.error = f"unreadable ({str(exc).removeprefix(f'cannot read {metrics_path}: ')}); run left out"
        skipped.append((metrics_path, run.error))
        return False
    for line, row in enumerate(rows, start=2):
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
        return False
    return True


def _one_copy(runs: list[Run], skipped: list) -> list[Run]:
    """``runs`` with one copy of each (configuration, seed): the finished one, then the longer, then the first
    in ``os.walk``'s sorted order; the others said in ``skipped``."""
    copies: dict[tuple, list[tuple[int, Run]]] = defaultdict(list)
    for k, r in enumerate(runs):
        copies[r.key + (r.seed,)].append((k, r))
    kept = {}
    for key, indexed in copies.items():
        kept[key] = max(indexed, key=lambda kr: (not kr[1].partial, kr[1].reached, -kr[0]))[1]
        for _, r in indexed:
            if r is not kept[key]:
                skipped.append(
                    (r.path, f"duplicate of {kept[key].path} (same configuration and seed {r.seed}); counted once")
                )
    return [r for r in runs if kept[r.key + (r.seed,)] is r]


def group(runs: list[Run]) -> dict:
    """{cell key (Run.key): runs}: one configuration per cell."""
    out = defaultdict(list)
    for r in runs:
        out[r.key].append(r)
    return out
