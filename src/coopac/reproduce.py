"""``coopac reproduce``: the seed paper's MuJoCo experiment as data, run locally or on a Ray cluster.

    coopac reproduce list                                   # campaigns, and the paper's cells with their numbers
    coopac reproduce run paper --cells sw:HalfCheetah --workers 2   # one Table-1 cell: SW, Our SW (I), (II)
    coopac reproduce run paper --cells sw:HalfCheetah --stop-by 13:30   # checkpoint, collect, stop at 13:30
    coopac reproduce run paper --table 1 --backend ray --ray-address auto   # all of Table 1 on a cluster
    coopac reproduce status paper --cells sw:HalfCheetah --workers 2
    coopac reproduce collect paper --cells sw:HalfCheetah   # the evidence: config, metrics, timing of each seed
    coopac report results/paper --out report/               # tables beside the paper's numbers

A campaign is a list of jobs (env, method, coop variant, seed) and the flags they train with; ``paper`` is
every cell of Tables 1 and 2 at the seed paper's protocol (spec 1.3: 256-256 networks, batch 256, 10k uniform
warm-up, 10 evaluation episodes every 10k steps, 1M steps, 5 seeds). ``--table``, ``--rows``, ``--cells``,
``--envs``, ``--coops`` and ``--seeds`` select part of one. A job runs as one ``coopac train`` process
(``coopac sweep``'s engine), so a stopped campaign continues where it stopped: a seed with ``done.json`` is
skipped, one with a checkpoint resumes bit-exactly. ``collect`` copies each seed's ``config.json``,
``metrics.csv``, ``timing.csv`` and, once finished, ``done.json`` (no checkpoints or replay), for seeds still
running too, with the run root recorded relative to the campaign, so that no evidence depends on the machine
that made it; ``run`` collects after every job and when it stops. ``--stop-by`` (or SIGTERM, what a scheduler
sends before preempting a job) stops every job at a checkpoint of the step it reached, so a campaign on a
machine lent for a fixed time loses nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil

from coopac import paper, plugins, rundir
from coopac.config import Config, parse_seeds
from coopac.errors import StorageError, UserError, storage_error
from coopac.flags import Parser, add_config_flags, add_stop_by_flag, config_from_args

KEPT_FILES = ("config.json", "metrics.csv", "timing.csv", "done.json", rundir.SEGMENTS)
REPLACED = "replaced.json"  # what collect replaced: the evidence's rows that a rerun from zero differed from
ENV_IDS = {"HalfCheetah": "HalfCheetah-v5", "Hopper": "Hopper-v5", "Walker2d": "Walker2d-v5", "Ant": "Ant-v5"}

# The seed paper's protocol (spec 1.3), written out so that a campaign does not move when a default does.
PROTOCOL_1M = (
    "--steps",
    "1000000",
    "--warmup",
    "10000",
    "--eval-every",
    "10000",
    "--eval-episodes",
    "10",
    "--hidden",
    "256,256",
    "--batch-size",
    "256",
    "--lr-actor",
    "1e-3",
    "--lr-critic",
    "1e-3",
)
# The same at 100k steps, evaluated every 5k (the short campaigns that preceded the 1M ones).
PROTOCOL_100K = ("--steps", "100000", "--warmup", "10000", "--eval-every", "5000", "--eval-episodes", "10")


@dataclasses.dataclass(frozen=True)
class Campaign:
    """Jobs as (env id, algo, coop) in the order they run, each for every seed of ``seeds``; ``stages`` puts
    some variants first (every seed of a stage before the next stage starts)."""

    name: str
    about: str
    cells: tuple  # ((env id, algo, coop), ...)
    seeds: str = "0-4"
    flags: tuple = PROTOCOL_1M
    stages: tuple = ()  # ((coop, ...), ...); default: one stage

    def jobs(self) -> list[tuple[str, str, str, int]]:
        """(env, algo, coop, seed) in run order: stage by stage, seed by seed, then the cells' order."""
        stages = self.stages or (tuple(dict.fromkeys(c for _, _, c in self.cells)),)
        out = []
        for stage in stages:
            for seed in parse_seeds(self.seeds):
                out += [(env, algo, coop, seed) for env, algo, coop in self.cells if coop in stage]
        return out


def _grid(envs, algos, coops) -> tuple:
    return tuple((e, a, c) for e in envs for a in algos for c in coops)


def paper_cells(tables=(1, 2)) -> tuple:
    """Every (env id, algo, coop) of the paper's tables (spec section 5), in ``paper.TABLE_VARIANTS``' order;
    "Our N-Step (II)", missing from the paper, included (it has no published number)."""
    cells = []
    for table in tables:
        source = paper.TABLE1 if table == 1 else paper.TABLE2
        algos = dict.fromkeys(a for a, _ in source)
        for env in ENV_IDS.values():
            for algo in algos:
                for coop in paper.TABLE_VARIANTS[table]:
                    if (env, algo, coop) not in cells:
                        cells.append((env, algo, coop))
    return tuple(cells)


CAMPAIGNS = {
    c.name: c
    for c in (
        Campaign(
            "paper",
            "Every cell of the seed paper's Tables 1 and 2 at its protocol: 10 methods x 4 MuJoCo "
            "tasks x base / Our X (II) / Our X (I) (and the actor/critic ablations of CAL and MC), 5 seeds x "
            "1M steps.",
            paper_cells(),
            stages=(("none", "II"), ("I", "actor", "critic")),
        ),
        Campaign(
            "td3-paper-100k",
            "TD3 with the TD3 paper's settings (400-300 MLPs, batch 100, Adam 1e-3, 10k "
            "uniform start steps, eval every 5k with 10 episodes, target noise 0.2 clip 0.5, exploration 0.1, "
            "policy delay 2), 100k steps. Reference (TD3 paper, MuJoCo v1, 10 seeds): mean of each seed's "
            "evaluations in [90k, 100k] 5403 (std 471); evaluation at 100k 5514 (584).",
            _grid(["HalfCheetah-v5"], ["td3"], ["none"]),
            flags=PROTOCOL_100K
            + (
                "--hidden",
                "400,300",
                "--batch-size",
                "100",
                "--lr-actor",
                "1e-3",
                "--lr-critic",
                "1e-3",
                "--target-noise",
                "0.2",
                "--noise-clip",
                "0.5",
                "--explore-noise",
                "0.1",
                "--actor-delay",
                "2",
                "--target-period",
                "2",
            ),
        ),
        Campaign(
            "coop-td3-100k",
            "TD3 vs Our TD3 (I) vs Our TD3 (II), the paper's protocol networks (256-256, "
            "batch 256, 10k warm-up), eval every 5k steps, 100k steps.",
            _grid(["HalfCheetah-v5", "Hopper-v5"], ["td3"], paper.TABLE_VARIANTS[1]),
            flags=PROTOCOL_100K,
        ),
        Campaign(
            "coop-darc-100k",
            "DARC vs Our DARC (I) vs Our DARC (II), settings as coop-td3-100k.",
            _grid(["HalfCheetah-v5", "Hopper-v5"], ["darc"], paper.TABLE_VARIANTS[1]),
            flags=PROTOCOL_100K,
        ),
    )
}


def campaign(name: str) -> Campaign:
    if name not in CAMPAIGNS:
        raise UserError(f"unknown campaign {name!r}; choose one of {', '.join(CAMPAIGNS)}")
    return CAMPAIGNS[name]


def _parse_cells(text: str) -> set:
    cells = set()
    for item in (x.strip() for x in text.split(",") if x.strip()):
        algo, sep, family = item.partition(":")
        if not sep or family not in ENV_IDS:
            raise UserError(f"--cells: expected METHOD:ENV with ENV one of {', '.join(ENV_IDS)}, got {item!r}")
        cells.add((ENV_IDS[family], algo))
    return cells


def select(c: Campaign, tables=None, rows=None, cells=None, envs=None, coops=None, seeds=None) -> list:
    """The campaign's jobs (env, algo, coop, seed) that the selections keep, in run order."""
    keep_cells = _parse_cells(cells) if cells else None
    if keep_cells:
        have = list(dict.fromkeys(algo for _, algo, _, _ in c.jobs()))
        unknown = sorted({algo for _, algo in keep_cells} - set(have))
        if unknown:
            raise UserError(
                f"--cells: campaign {c.name!r} has no method {', '.join(map(repr, unknown))} (its methods: "
                f"{', '.join(have)})"
            )
    keep_coops = set(_split(coops)) if coops else None
    if tables:
        wanted = {int(t) for t in _split(tables) if t in ("1", "2")}
        if not wanted or len(wanted) != len(_split(tables)):
            raise UserError(f"--table must be 1, 2 or 1,2, got {tables!r}")
        in_tables = set(paper_cells(tuple(sorted(wanted))))
    env_ids = {ENV_IDS.get(e, e) for e in _split(envs)} if envs else None
    seed_set = set(parse_seeds(seeds)) if seeds else None
    out = []
    for env, algo, coop, seed in c.jobs():
        if tables and (env, algo, coop) not in in_tables:
            continue
        if (rows and algo not in _split(rows)) or (keep_cells is not None and (env, algo) not in keep_cells):
            continue
        if (env_ids and env not in env_ids) or (keep_coops and coop not in keep_coops):
            continue
        if seed_set is not None and seed not in seed_set:
            continue
        out.append((env, algo, coop, seed))
    if not out:
        raise UserError(f"the selection keeps none of campaign {c.name!r}'s jobs (see coopac reproduce list)")
    return out


def _split(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def base_config(c: Campaign, runs: str, overrides: argparse.Namespace | None = None) -> Config:
    """The campaign's flags (then any config flags given to ``run``) as a Config rooted at ``runs``."""
    p = Parser(prog=f"coopac reproduce ({c.name})")
    add_config_flags(p)
    cfg = config_from_args(p.parse_args(list(c.flags)))
    if overrides is not None:
        cfg = config_from_args(overrides, cfg)
    return dataclasses.replace(cfg, out=runs)


def build_jobs(c: Campaign, selected: list, base: Config) -> list:
    from coopac.sweep import Job, check_constants

    jobs = []
    for env, algo, coop, seed in selected:
        cfg = dataclasses.replace(base, env=env, algo=algo, coop=coop, seeds=[seed], method_args=dict(base.method_args))
        plugins.settle(cfg)
        check_constants(cfg)
        jobs.append(Job(cfg))
    return jobs


def config_mismatch(job, seed_dir: str) -> str:
    """How the configuration recorded in ``seed_dir`` differs from the job's (its experiment-defining settings,
    as the report compares them), e.g. "steps 1200 (campaign: 1000000)"; "" where it is the same or there is
    no record. A seed of another configuration is never the campaign's evidence."""
    path = os.path.join(seed_dir, "config.json")
    if not os.path.exists(path):
        return ""
    from coopac.report.runs import COOP_SETTINGS, settings_of

    try:
        record = rundir.read_json(path)
        mine = settings_of(record["config"], record.get("method"))
    except (UserError, KeyError, TypeError):
        return "its config.json is unreadable"
    want = settings_of(job.cfg.to_dict())
    moot = set(COOP_SETTINGS) - {"coop", "pairs"} if job.cfg.coop == "none" else set()  # no loss to set up
    keys = sorted(k for k in set(mine) | set(want) if mine.get(k) != want.get(k) and k not in moot)
    return ", ".join(f"{k} {mine.get(k)!r} (campaign: {want.get(k)!r})" for k in keys)


def foreign_seeds(jobs: list, runs: str, results: str) -> list[str]:
    """A line for each job whose seed directory, in the run root or the evidence, holds another configuration."""
    lines = []
    for job in jobs:
        for where, d in (("run root", job.dirs[0]), ("evidence", collected(job, runs, results))):
            diff = config_mismatch(job, d)
            if diff:
                lines.append(f"{job.name} in the {where} ({d}): {diff}")
    return lines


# -- collect ------------------------------------------------------------------------------------------------
def seed_dirs(runs: str) -> list[str]:
    """Every seed directory (one with config.json) below ``runs``, sorted."""
    found = []
    for here, dirs, files in os.walk(runs):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in ("checkpoint", "replay", "tb", "videos"))
        if "config.json" in files:
            found.append(here)
    return found


def collect(runs: str, results: str, notes: list | None = None, jobs: list | None = None) -> list[tuple[str, bool]]:
    """Copy the kept files of every seed below ``runs`` (finished or not; not yet evaluated: skipped) into ``results``
    in the same layout; ``config.json``'s run root is written as ``"."`` (the results directory itself), never a
    machine's path.

    Where the evidence holds more evaluations of a seed than the run root (the seed restarted from zero on
    another machine), the rows both have are compared (bit-exact resume: they are equal) and the evidence is
    kept until the rerun passes it; ``notes`` gets a line saying what was found. With ``jobs`` (a campaign's),
    only their seed directories are collected, and none whose configuration is not the job's
    (``config_mismatch``): rows of another experiment never enter a campaign's evidence. Returns (relative
    seed directory, finished?) of each seed copied."""
    copied: list[tuple[str, bool]] = []
    if not os.path.isdir(runs):
        return copied
    if os.path.exists(results) and not os.path.isdir(results):
        raise UserError(f"--results {results!r} is a file, not a directory")
    expected = None if jobs is None else {os.path.relpath(j.dirs[0], runs): j for j in jobs}
    try:
        _collect_into(runs, results, notes, copied, expected)
    except StorageError:
        raise
    except OSError as exc:  # a read-only or full disk under the evidence: one line naming it
        raise storage_error(exc, exc.filename or results, "the evidence") from None
    return copied


def _collect_into(runs: str, results: str, notes: list | None, copied: list, expected: dict | None) -> None:
    for here in seed_dirs(runs):
        rel = os.path.relpath(here, runs)
        dest = os.path.join(results, rel)
        if expected is not None:
            job = expected.get(rel)
            diff = "" if job is None else config_mismatch(job, here)
            if job is None or diff:
                if notes is not None and job is not None:
                    notes.append(f"{rel}: not collected, another configuration than the campaign's: {diff}")
                continue
        if not rundir.read_csv(os.path.join(here, "metrics.csv")) and not os.path.exists(
            os.path.join(here, "done.json")
        ):
            continue  # started, no evaluation yet: nothing to keep (a config.json alone is no evidence)
        behind, note = compare_rows(os.path.join(dest, "metrics.csv"), os.path.join(here, "metrics.csv"))
        if note and notes is not None:
            notes.append(f"{rel}: {note}")
        if behind:
            continue
        os.makedirs(dest, exist_ok=True)
        if note:  # the rerun differs from the evidence's rows and has passed them: say what it replaces
            record_replacement(dest, here)
        for name in KEPT_FILES:
            src = os.path.join(here, name)
            if not os.path.exists(src):
                continue
            if name == "config.json":
                record = rundir.read_json(src)
                record["config"]["out"] = "."
                rundir.write_json(os.path.join(dest, name), record)
            else:
                shutil.copyfile(src, os.path.join(dest, name) + ".tmp")
                os.replace(os.path.join(dest, name) + ".tmp", os.path.join(dest, name))
        finished = os.path.exists(os.path.join(here, "done.json"))
        copied.append((rel, finished))


def replacement(old_dir: str, new_dir: str) -> dict:
    """What replacing ``old_dir``'s rows by ``new_dir``'s changes: the first step where they differ, and the
    mean evaluation return of each over the final window (the last 10%) of the steps both hold."""
    old, new = (rundir.read_csv(os.path.join(d, "metrics.csv")) for d in (old_dir, new_dir))
    old_at = {int(r["step"]): float(r["return_mean"]) for r in old}
    new_at = {int(r["step"]): float(r["return_mean"]) for r in new}
    both = sorted(set(old_at) & set(new_at))
    cfg = rundir.read_json(os.path.join(new_dir, "config.json"))["config"]
    horizon = both[-1] if both else 0
    window = [s for s in both if s > horizon - rundir.final_window(horizon, int(cfg["eval_every"]))]
    kind = lambda d: rundir.read_json(os.path.join(d, "config.json")).get("versions", {}).get("cpu")  # noqa: E731
    return {
        "first_difference": next((s for s in both if old_at[s] != new_at[s]), None),
        "replaced_evaluations": len(old),
        "replaced_cpu": kind(old_dir) if os.path.exists(os.path.join(old_dir, "config.json")) else None,
        "common_horizon": horizon,
        "window": [window[0], window[-1]] if window else None,
        "replaced_window_mean": sum(old_at[s] for s in window) / len(window) if window else None,
        "new_window_mean": sum(new_at[s] for s in window) / len(window) if window else None,
    }


def record_replacement(dest: str, new_dir: str) -> None:
    """Append to ``dest/replaced.json`` what the rows of ``new_dir`` replace there (``replacement``)."""
    path = os.path.join(dest, REPLACED)
    history = rundir.read_json(path).get("replacements", []) if os.path.exists(path) else []
    rundir.write_json(path, {"replacements": history + [{**replacement(dest, new_dir), "derived": False}]})


def compare_rows(collected_path: str, run_path: str) -> tuple[bool, str]:
    """(the run root is behind the evidence?, a note). Behind: the evidence has evaluations the run has not
    reached, so it is kept; the note says whether the rows both hold are equal."""
    old, new = rundir.read_csv(collected_path), rundir.read_csv(run_path)
    mismatch = next((r["step"] for r, o in zip(new, old) if r != o), None)
    if len(new) >= len(old):
        return False, "" if mismatch is None else f"rows differ from the collected ones at step {mismatch}; replaced"
    if mismatch is not None:
        return True, (
            f"rerun DIFFERS from the collected rows at step {mismatch}; the collected {len(old)} evaluation(s) kept"
        )
    return True, (
        f"rerun reproduced the first {len(new)} of {len(old)} collected evaluation(s) exactly; the "
        "collected rows are kept until it passes them"
    )


# -- status -------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class SeedStatus:
    job: str
    steps: int
    done: int  # environment steps reached (last evaluation)
    last_return: float | None
    rate: float | None  # steps/s over the last evaluations, evaluation time included
    state: str  # done | running | stopped | elsewhere (only collected rows here: restarts from 0) | new
    made_on: str | None = None  # the CPU kind its config.json records (XLA's last bits depend on it)
    rerun: str = ""  # a rerun from 0 behind the collected rows: whether the rows both hold are equal
    assumed: float | None = None  # no rate of its own yet: the rate its time left assumes (``status``)
    seconds: float = 0.0  # wall-clock seconds its timing.csv records, every segment summed
    segments: list = dataclasses.field(default_factory=list)  # segments.jsonl (rundir.read_segments)
    cell: str = ""  # env and method label, e.g. "HalfCheetah-v5 sw-II"
    foreign: str = ""  # its seed directory holds another configuration (``config_mismatch``)

    @property
    def steps_left(self) -> int:
        if self.state == "done":
            return 0
        return self.steps - (0 if self.state in ("elsewhere", "foreign") else self.done)

    @property
    def seconds_left(self) -> float | None:
        if self.state == "done":
            return 0.0
        rate = self.rate or self.assumed
        return None if not rate else self.steps_left / rate


def learning_rate(timing: list[dict], warmup: int, last: int = 10) -> float | None:
    """Steps/s of the learning phase from timing.csv rows, evaluations included: over the last ``last``
    intervals after the warm-up, sum(steps) / sum(steps / sps + eval seconds)."""
    rows, prev, steps, seconds = [], 0, 0, 0.0
    for row in timing:
        try:
            step, sps, ev = int(row["step"]), float(row["sps"]), float(row["eval_seconds"])
        except (KeyError, TypeError, ValueError):
            continue
        if prev >= warmup and step > prev and sps > 0:
            rows.append((step - prev, (step - prev) / sps + ev))
        prev = step
    for dstep, dsec in rows[-last:]:
        steps, seconds = steps + dstep, seconds + dsec
    return steps / seconds if seconds > 0 else None


def collected(job, runs: str, results: str) -> str:
    """The job's seed directory in the evidence."""
    return os.path.join(results, os.path.relpath(job.dirs[0], runs))


def finished(job, runs: str, results: str) -> bool:
    """Done here, or done in the collected evidence (made on another machine), with the job's configuration."""
    evidence = collected(job, runs, results)
    return (job.status() == "done" and not config_mismatch(job, job.dirs[0])) or (
        os.path.exists(os.path.join(evidence, "done.json")) and not config_mismatch(job, evidence)
    )


def seed_status(job, runs: str, results: str) -> SeedStatus:
    """The job's seed: steps reached, last evaluation, rate and state, read from the run root, or from the
    collected evidence where the run root lacks the seed; for a rerun still behind the evidence, whether the
    rows both hold are equal so far (``compare_rows``)."""
    d, here, rerun = job.dirs[0], True, ""
    if os.path.exists(os.path.join(d, "config.json")):
        behind, note = compare_rows(
            os.path.join(collected(job, runs, results), "metrics.csv"), os.path.join(d, "metrics.csv")
        )
        rerun = note if behind else ""
    else:
        d, here = collected(job, runs, results), False
    cfg_path = os.path.join(d, "config.json")
    started = os.path.exists(cfg_path)
    metrics, timing = (rundir.read_csv(os.path.join(d, f)) for f in ("metrics.csv", "timing.csv"))
    made_on = rundir.read_json(cfg_path).get("versions", {}).get("cpu") if started else None
    evaluations = numeric_rows(metrics)  # a torn or garbage row is left out, as the report leaves it out
    reached = evaluations[-1][0] if evaluations else 0
    last = evaluations[-1][1] if evaluations else None
    if os.path.exists(os.path.join(d, "done.json")):
        state = "done"
    elif rundir.lock_holder(job.dirs[0]):
        state = "running"
    elif not started:
        state = "new"
    else:  # a stopped run resumes from its checkpoint; rows collected from another machine start over
        state = "stopped" if here else "elsewhere"
    foreign = config_mismatch(job, d)
    if foreign:  # another experiment's seed: nothing of it counts for the campaign
        state, reached = "foreign", 0
    rate = learning_rate(timing, job.cfg.warmup)
    out = SeedStatus(job.name, job.cfg.steps, reached, last, rate, state, made_on, rerun)
    out.foreign = foreign
    out.seconds, out.segments = timed_seconds(timing), rundir.read_segments(d)
    out.cell = f"{job.cfg.env} {rundir.method_label(job.cfg.algo, job.cfg.coop, job.cfg.pairs)}"
    return out


def numeric_rows(metrics: list[dict]) -> list[tuple[int, float]]:
    """(step, return_mean) of the rows of a metrics.csv that read as numbers, in file order."""
    out = []
    for row in metrics:
        try:
            out.append((int(row["step"]), float(row["return_mean"])))
        except (KeyError, TypeError, ValueError):
            continue
    return out


def timed_seconds(timing: list[dict]) -> float:
    """Wall-clock seconds of a seed's training so far: each process restarts timing.csv's ``wall_time``
    clock, so the seconds are the sum of each segment's last ``wall_time``."""
    total, prev = 0.0, None
    for row in timing:
        try:
            wall = float(row["wall_time"])
        except (KeyError, TypeError, ValueError):
            continue
        if prev is not None and wall < prev:
            total += prev
        prev = wall
    return total + (prev or 0.0)


def reproducible_here(segments: list[dict], kind: str, cpus: int) -> str:
    """Which of a seed's segments this machine can rerun bit for bit (same CPU kind and XLA CPU count):
    "all", "none", "k of n", with "?" for segments whose machine was not recorded; "" without a record."""
    if not segments:
        return ""
    known = [g for g in segments if (g.get("versions") or {}).get("cpu")]
    same = sum((g["versions"]["cpu"], g["versions"].get("cpus")) == (kind, cpus) for g in known)
    text = (
        "all"
        if same == len(segments)
        else "none"
        if not same and len(known) == len(segments)
        else f"{same} of {len(segments)}"
    )
    return text + ("?" if len(known) < len(segments) else "")


def status(jobs: list, workers: int, runs: str, results: str) -> tuple[list[SeedStatus], float | None]:
    """Every job's :func:`seed_status`, and the campaign's time left on ``workers`` parallel jobs; a seed with
    no rate of its own yet is ``assumed`` to run at the median rate of its method and variant, else of all.
    Returns (per seed, seconds left or None when no rate is known yet)."""
    out = [seed_status(job, runs, results) for job in jobs]
    known = [s.rate for s in out if s.rate]
    if not known:
        return out, None
    import numpy as np

    by_kind: dict = {}
    for job, s in zip(jobs, out):
        if s.rate:
            by_kind.setdefault((job.cfg.algo, job.cfg.coop), []).append(s.rate)
    for job, s in zip(jobs, out):
        if not s.rate:
            s.assumed = float(np.median(by_kind.get((job.cfg.algo, job.cfg.coop), known)))
    # greedy schedule of the remaining jobs in run order on `workers` workers (what the local runner does)
    free = [0.0] * max(1, workers)
    for s in out:
        free[free.index(min(free))] += s.seconds_left or 0.0
    return out, max(free)


def _hours(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def other_kind_lines(rows: list[SeedStatus], here: str) -> list[str]:
    """A line for each seed that restarts from 0 on this machine while its collected rows were made on another
    kind of CPU: the rerun cannot reproduce them to the last bit (``collect`` keeps them until it passes them)."""
    return [
        f"  {s.job}: made on {s.made_on}, this machine is {here}: its rerun from 0 will differ in the last bits "
        "(the collected rows are kept until it passes them)"
        for s in rows
        if s.state == "elsewhere" and s.made_on and s.made_on != here
    ]


def core_hours_lines(rows: list[SeedStatus]) -> list[str]:
    """Per cell: the core-hours its seeds' timing.csv records so far (one core per job: --threads 1)."""
    cells: dict = {}
    for s in rows:
        spent, seeds = cells.get(s.cell, (0.0, 0))
        cells[s.cell] = (spent + s.seconds, seeds + bool(s.seconds))
    total = sum(v[0] for v in cells.values())
    lines = [f"core-hours so far (timing.csv, one core per job): {total / 3600:.1f} in all"]
    lines += [f"  {cell:<40} {spent / 3600:6.1f} over {seeds} seed(s)" for cell, (spent, seeds) in cells.items()]
    return lines


def status_text(
    rows: list[SeedStatus], total: float | None, workers: int, here: str | None = None, cpus: int | None = None
) -> str:
    here = here or rundir.cpu_kind()
    if cpus is None:
        from coopac.resources import allowed_cpus

        cpus = len(allowed_cpus())
    lines = [
        f"{'job':<44} {'state':<9} {'steps':>9} {'of':>9} {'last eval':>10} {'steps/s':>8} {'core-h':>7}"
        f" {'bit-exact here':>14} {'left':>8}"
    ]
    for s in rows:
        last = "" if s.last_return is None else f"{s.last_return:.1f}"
        rate = "" if not s.rate else f"{s.rate:.1f}"
        left = ("~" if s.assumed and s.state != "done" else "") + _hours(s.seconds_left)
        spent = f"{s.seconds / 3600:.2f}" if s.seconds else ""
        exact = reproducible_here(s.segments, here, cpus)
        lines.append(
            f"{s.job:<44} {s.state:<9} {s.done:>9,} {s.steps:>9,} {last:>10} {rate:>8} {spent:>7} {exact:>14} {left:>8}"
        )
    counts = {k: sum(s.state == k for s in rows) for k in ("done", "running", "stopped", "elsewhere", "foreign", "new")}
    lines.append(
        ", ".join(f"{v} {k}" for k, v in counts.items() if v or k not in ("elsewhere", "foreign"))
        + f"; time left on {workers} worker(s): {_hours(total)}"
    )
    lines += core_hours_lines(rows)
    if any(s.assumed and s.state != "done" for s in rows):
        lines.append("~: no rate of its own yet; at the median rate of its method and variant (else of all seeds)")
    if any(s.segments for s in rows):
        lines.append(
            f"bit-exact here: the seed's segments (segments.jsonl) made on this machine's CPU kind ({here}) and "
            f"count ({cpus}), which a rerun here reproduces to the last bit; ?: some segments' machine unrecorded"
        )
    if counts["elsewhere"]:
        lines.append("elsewhere: rows collected from another machine, no checkpoint here: the seed restarts from 0")
        lines += other_kind_lines(rows, here)
    lines += [f"{s.job}: {s.rerun}" for s in rows if s.rerun]
    lines += [f"{s.job}: FOREIGN, recorded with another configuration: {s.foreign}" for s in rows if s.foreign]
    return "\n".join(lines)


# -- command ------------------------------------------------------------------------------------------------
def add_arguments(p) -> None:
    """``coopac reproduce``'s flags, on the parser ``coopac.cli`` made for it."""
    cmds = p.add_subparsers(dest="reproduce_command", required=True, parser_class=Parser)
    cmds.add_parser("list", help="the campaigns and the paper's cells with their published numbers")
    for name, text in (
        ("run", "run a campaign (or part of it); resumable"),
        ("status", "per seed: steps, last evaluation, steps/s, time left"),
        ("collect", "copy every seed's evidence (no checkpoints) into the results directory"),
    ):
        q = cmds.add_parser(name, help=text)
        q.add_argument("campaign", nargs="?", default="paper", help="campaign name (default: paper)")
        q.add_argument("--runs", default=None, help="run root (default: runs/<campaign>)")
        q.add_argument(
            "--results",
            default=None,
            help="the evidence's root: seeds are collected into (and a seed "
            "finished there is not run again) <results>/<campaign> (default: results)",
        )
        q.add_argument("--table", default=None, help="keep the cells of Table 1, 2 or 1,2")
        q.add_argument("--rows", default=None, help="keep these base methods, e.g. sw,darc")
        q.add_argument("--cells", default=None, help="keep these cells, METHOD:ENV, e.g. sw:HalfCheetah")
        q.add_argument("--envs", default=None, help="keep these envs (HalfCheetah or HalfCheetah-v5, ...)")
        q.add_argument("--coops", default=None, help="keep these variants, e.g. none,II")
        q.add_argument("--seeds", default=None, help="keep these seeds, e.g. 0-1")
        q.add_argument("--workers", type=int, default=None, help="parallel jobs (default: one per core)")
        from coopac.sweep import add_storage_flags

        add_storage_flags(q, gpus=name == "run")
        q.add_argument(
            "--smoke",
            action="store_true",
            help="the campaign's protocol scaled down (2000 steps, warm-up 500, an evaluation of 2 episodes every "
            "500), in runs/<campaign>-smoke and <results>/<campaign>-smoke: a check of the machinery, never evidence",
        )
        if name == "run":
            _add_run_flags(q)
        g = q.add_argument_group(
            "overrides",
            "config flags that replace the campaign's own: a different experiment, which needs --runs and "
            "--results of its own (status and collect take the same flags to find it)",
        )
        add_config_flags(g, skip=("algo", "env", "coop", "seeds", "out"))
    p.set_defaults(handler=cmd_reproduce)


def _add_run_flags(q) -> None:
    """``reproduce run``'s own flags: how the jobs are carried out."""
    from coopac.sweep import add_pin_flag

    q.add_argument("--no-progress", action="store_true", help="accepted as train takes it (jobs log to files, no bar)")
    q.add_argument("--threads", type=int, default=1, help="compute threads per job (default 1)")
    q.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes (default) or Ray tasks (coopac sweep's engine)",
    )
    q.add_argument("--ray-address", default=None, help="ray: a running cluster (default: start one here)")
    q.add_argument("--retries", type=int, default=3, help="ray: retries of a failed job (it resumes)")
    add_stop_by_flag(
        q,
        "every job checkpoints and stops at WHEN, no job starts after it, and the rows of "
        "every seed so far are collected",
    )

    add_pin_flag(q)


def cmd_reproduce(args) -> int:
    if args.reproduce_command == "list":
        print(list_text())
        return 0
    from coopac.sweep import with_storage

    return with_storage(args, "runs", _reproduce)


def _reproduce(args, storage) -> int:
    c = campaign(args.campaign)
    smoke = getattr(args, "smoke", False)
    name = c.name + ("-smoke" if smoke else "")
    from coopac.flags import given_fields

    changed = sorted(given_fields(args) - {"seeds"})  # --seeds selects jobs; the others change the experiment
    if changed and not smoke and (args.runs is None or args.results is None):
        flags = ", ".join("--" + k.replace("_", "-") for k in changed)
        raise UserError(
            f"{flags} {'changes' if len(changed) == 1 else 'change'} campaign {c.name!r}'s protocol: a different "
            "experiment, which must not land among its runs or evidence; give it --runs and --results of its "
            "own, or use --smoke (the protocol scaled down, in runs/ and results/ of its own)"
        )
    runs = args.runs or os.path.join("runs", name)
    results = os.path.join(args.results or "results", name)
    for flag, path in (("--runs", runs), ("--results", args.results)):
        if path is not None and os.path.exists(path) and not os.path.isdir(path):
            raise UserError(f"{flag} {path!r} is a file, not a directory")
        if path is not None:
            rundir.refuse_inside_run(path, flag)
    real_runs, real_results = os.path.realpath(runs), os.path.realpath(results)
    if os.path.commonpath([real_runs, real_results]) in (real_runs, real_results):
        raise UserError(
            f"--runs {runs!r} and the evidence {results!r} overlap: the evidence is a copy of the runs' rows kept "
            "apart from them (a seed trained again from zero must not touch it); give them separate directories"
        )
    from coopac.sweep import check_counts

    check_counts(workers=getattr(args, "workers", None), threads=getattr(args, "threads", None))
    selected = select(c, args.table, args.rows, args.cells, args.envs, args.coops, args.seeds)
    overrides = argparse.Namespace(**{k: v for k, v in vars(args).items() if k != "seeds"})  # --seeds selects
    if smoke:  # the protocol scaled down, then any flag given on top
        overrides = _smoke_overrides(overrides)
    base = base_config(c, os.path.abspath(runs), overrides)  # the driver's path, whatever node a job runs on
    from coopac import sweep

    jobs = sweep.storage_jobs(build_jobs(c, selected, base), storage)
    workers = args.workers or os.cpu_count() or 1
    if args.reproduce_command == "status":
        rows, total = status(jobs, workers, runs, results)
        print(status_text(rows, total, workers))
        return 0
    if args.reproduce_command == "collect":
        if not os.path.isdir(runs):  # a mistyped --runs would otherwise collect nothing, silently
            raise UserError(f"--runs {runs!r}: no such run root (where `coopac reproduce run` trained the seeds)")
        notes: list = []
        _print_collected(collect(runs, results, notes, jobs), results, notes)
        return 0
    return _run(jobs, args, runs, results, workers, storage)


def _run(jobs: list, args, runs: str, results: str, workers: int, storage=None) -> int:
    from coopac import mirror, sweep

    def gather(*_) -> None:  # the rows of every seed so far, into the evidence
        if storage is not None:
            mirror.fetch_rows(storage, runs)
        collect(runs, results, notes, jobs)

    rundir.check_out_dir(runs, "--runs")
    foreign = foreign_seeds(jobs, runs, results)
    if foreign:
        raise UserError(
            "seed directories of another configuration than the campaign's: "
            + "; ".join(foreign[:3])
            + (f"; ... ({len(foreign)} in all)" if len(foreign) > 3 else "")
            + ". Move them away, or give this experiment --runs and --results of its own"
        )
    elsewhere = [j for j in jobs if j.status() != "done" and finished(j, runs, results)]
    jobs = [j for j in jobs if j not in elsewhere]
    print(
        f"coopac reproduce {args.campaign}: {len(jobs)} job(s) into {storage.uri if storage else runs}, "
        f"{len(elsewhere)} finished in "
        f"{results} already; evidence into {results}",
        flush=True,
    )
    for line in other_kind_lines([seed_status(j, runs, results) for j in jobs], rundir.cpu_kind()):
        print(line.strip(), flush=True)
    notes: list = []
    try:
        if args.backend == "ray":
            out = sweep.run_ray(
                jobs,
                args.ray_address,
                args.threads,
                args.retries,
                workers=args.workers,
                on_done=gather,
                deadline=args.stop_by,
                gpus=args.gpus_per_job,
            )
        else:
            out = sweep.run_local(
                jobs,
                workers,
                args.threads,
                progress=False,
                on_done=gather,
                pin=args.pin,
                deadline=args.stop_by,
            )
    finally:  # however the run stops, the rows of every seed so far are kept
        if storage is not None:
            mirror.fetch_rows(storage, runs)
        _print_collected(collect(runs, results, notes, jobs), results, notes)
    failed = sweep.failures(out)
    print(f"coopac reproduce: {sweep.summary(jobs, out)}", flush=True)
    return 1 if failed else 0


# ``--smoke``: the campaign's protocol scaled down consistently (warm-up, evaluation and buffer with the
# budget), for a minute's check of a campaign's machinery; its runs and evidence go to <campaign>-smoke.
SMOKE = {"steps": 2000, "warmup": 500, "eval_every": 500, "eval_episodes": 2, "buffer_size": 2000}


def _smoke_overrides(args: argparse.Namespace) -> argparse.Namespace:
    values = vars(args).copy()
    for key, value in SMOKE.items():
        if values.get(key) is None:
            values[key] = value
    return argparse.Namespace(**values)


def _print_collected(copied, results, notes=()) -> None:
    for note in dict.fromkeys(notes):
        print(f"collect: {note}", flush=True)
    done = sum(f for _, f in copied)
    print(f"collected {len(copied)} seed(s) into {results} ({done} finished, {len(copied) - done} not)", flush=True)


def list_text() -> str:
    lines = []
    for c in CAMPAIGNS.values():
        jobs = c.jobs()
        lines += [
            f"{c.name}: {len(jobs)} jobs ({len(c.cells)} configuration{'s' * (len(c.cells) != 1)} x seeds {c.seeds})",
            f"  {c.about}",
            f"  flags: {' '.join(c.flags)}",
        ]
    lines += [
        "",
        "The paper's cells (spec section 5; MuJoCo -v2, 1M steps, 5 seeds; '?' = uncertain in the "
        "transcription), select with --cells METHOD:ENV:",
    ]
    for table, source in ((1, paper.TABLE1), (2, paper.TABLE2)):
        for (algo, coop), row in source.items():
            cells = "  ".join(
                f"{fam} {m:.0f}±{s:.0f}" + ("?" if (algo, coop, fam) in paper.UNCERTAIN else "")
                for fam, (m, s) in row.items()
            )
            lines.append(f"  table {table}  {algo:>5} {coop:<6} {cells}")
    return "\n".join(lines)
