"""Preparing a run's directories and resuming a trainer: the run ``--resume PATH`` continues (``resumed_config``),
what ``--resume`` and ``--overwrite`` mean for the directories (``prepare``), which checkpoint step every seed
continues from, and the host-side pieces of a seed's checkpoint that are not the learner's parameter tree
(N-Step's staged episode, the env's state as JSON).

A seed keeps its two newest checkpoints (``checkpoint.save``). A resume loads every intact one, says which
it passed over, and continues all seeds from the newest step that each of them has intact; a seed whose own
newest is later (a kill between two seeds' writes) recomputes those steps bit for bit. Where checkpoints
exist but no step is common to every seed, nothing is changed and the resume refuses.

``--resume RUN --steps N`` extends the budget (``extend``): every seed's config.json takes the new budget and
records the old one under ``extended``; the replay file grows at the next open (``grown_from``) and the
checkpoints written under an earlier budget still load. Rewriting config.json is the one commit point.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from coopac import checkpoint as ckpt
from coopac import rundir
from coopac._version import __version__
from coopac.config import Config
from coopac.errors import UserError

if TYPE_CHECKING:
    from coopac.plan import RunPlan


@dataclass
class RunDirs:
    """A run's seed directories, prepared: each locked, holding its config.json (``records``, as written or as
    found by a resume); ``resuming``: every seed continues from its checkpoints (else the run starts at 0)."""

    dirs: list[str]
    locks: list
    resuming: bool
    records: list[dict]


def resumed_config(path: str) -> tuple[Config, str]:
    """What ``--resume PATH`` continues: the recorded config of its seed directory (``seed_dir``) and the run
    root its seeds are in now (a moved run resumes in place)."""
    run_dir = seed_dir(path)
    return recorded_config(run_dir), os.path.dirname(os.path.abspath(run_dir))


def seed_dir(path: str) -> str:
    """``--resume``'s seed directory: ``path`` itself, or, for a run root ``<out>/<env>/<method>`` (or the
    ``--out`` directory of one run) as ``eval`` takes, the first seed of the one run trained there (a root
    holding seeds trained separately is ambiguous: the error lists them)."""
    if os.path.isfile(os.path.join(path, "config.json")) or not os.path.isdir(path):
        return path
    path = rundir.one_run_root(path, "--resume")
    runs: dict = {}
    for name in rundir.seed_dirs(path):
        found = os.path.join(path, name)
        seeds = rundir.read_json(os.path.join(found, "config.json")).get("config", {}).get("seeds")
        runs.setdefault(repr(seeds), []).append(found)
    if len(runs) == 1:
        return next(iter(runs.values()))[0]
    if runs:
        listed = ", ".join(dirs[0] for dirs in runs.values())
        raise UserError(f"--resume {path!r} holds {len(runs)} separately trained runs; resume one of: {listed}")
    return path


def recorded_config(run_dir: str) -> Config:
    """The config ``run_dir``'s config.json records, ``out`` set to where the run is now."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise UserError(f"--resume {run_dir!r}: no config.json there (expected a seed directory)")
    record = rundir.read_json(path)
    try:
        cfg = Config.from_record(record["config"])
    except (KeyError, TypeError) as exc:
        raise UserError(f"{path} is not a coopac config ({exc})") from None
    # The run is resumed where it is now (its seeds are the siblings seed<k> of RUN_DIR), even if it was moved
    # out of <out>/<env>/<method>/; out is where that would be, for the record.
    name = os.path.basename(os.path.normpath(run_dir))
    seed = record.get("seed")
    if name != f"seed{seed}":  # a run keeps its seeds in sibling directories seed<k>
        raise UserError(
            f"--resume {run_dir!r}: config.json says seed {seed}, so the directory must be named "
            f"seed{seed}; rename it back"
        )
    return dataclasses.replace(cfg, out=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(run_dir)))))


def prepare(plan: RunPlan) -> RunDirs:
    """Lock and check ``plan``'s seed directories, then create them with the plan's records as their
    config.json. A directory holding a run is refused without ``plan.options.resume`` or ``.overwrite``;
    ``resume`` needs every seed's directory (or none) and the same configuration (``.extend_from``: or the
    same with a smaller ``steps``, which becomes ``cfg.steps``); ``overwrite`` removes what is there. A
    refusal leaves every lock file as it was."""
    cfg, dirs, options = plan.cfg, plan.dirs, plan.options
    if options.mirror is not None:  # before anything is created, here or there
        check_mirror(options.mirror, cfg, dirs, options.resume, options.overwrite)
    if options.run_root is None:
        rundir.check_out_dir(cfg.out)
    locks: list = []
    try:
        for d in dirs:  # before anything in them is read or changed
            locks.append(rundir.RunLock(d))
        extend = options.extend_from is not None
        resuming = _check_and_make(cfg, dirs, options.resume, options.overwrite, plan.records, extend)
        records = [rundir.read_json(os.path.join(d, "config.json")) for d in dirs]
    except BaseException:  # refused: every lock file as it was, none left for seeds never trained
        for lock in locks:
            lock.abandon()
        raise
    return RunDirs(dirs, locks, resuming, records)


def check_mirror(uri: str, cfg: Config, dirs: list[str], resume: bool, overwrite: bool) -> None:
    """``--mirror URI`` before anything is written: each seed's copy there (``URI/seed<k>``) is empty, or on
    ``resume`` this run's own (its config.json the same run, whatever its budget); ``overwrite`` lets the
    run's pushes replace what is there. A local ``URI`` is a tree of its own: not inside a run directory,
    neither inside nor around the run's directories or its ``--out`` (a report would count the run twice)."""
    import json

    from coopac import mirror

    storage = mirror.Storage(uri)
    if storage.fs.type_name == "local":
        rundir.refuse_inside_run(storage.base, "--mirror", "mirror the run to a place of its own")
        base = os.path.realpath(storage.base)
        for root in (os.path.dirname(os.path.abspath(dirs[0])), cfg.out):
            root = os.path.realpath(root)
            if os.path.commonpath([base, root]) in (base, root):
                raise UserError(
                    f"--mirror {uri!r} overlaps the run's directory {root}: the copy and the run must be separate "
                    "trees; mirror the run to a place of its own"
                )
    key = {**cfg.run_key(), "steps": None}
    for d in dirs:
        name = os.path.basename(os.path.normpath(d))
        try:
            held = not overwrite and storage.files(name)
        except OSError as exc:  # storage unreachable, no credentials: said before the run starts
            raise UserError(f"--mirror {uri!r}: {exc}") from None
        if not held:
            continue
        where = storage.join(name)
        if not resume:
            raise UserError(
                f"--mirror: {where} already holds a run's files; mirror this run to a place of its own, or pass "
                "--overwrite to replace them"
            )
        try:
            record = json.loads(storage.read_text(f"{name}/config.json"))
            stored = Config.stored_run_key(dict(record["config"]))
            same = f"seed{record['seed']}" == name and stored is not None and {**stored, "steps": None} == key
        except (OSError, ValueError, KeyError, TypeError, RecursionError):
            same = False
        if not same:
            raise UserError(
                f"--mirror: {where} holds files that are not this run's copy (another run, or no config.json); "
                "nothing was changed: mirror to a place of its own, or pass --overwrite to replace them"
            )


def _check_and_make(cfg: Config, dirs: list[str], resume: bool, overwrite: bool, records, extend: bool) -> bool:
    key = cfg.run_key()
    existing = [d for d in dirs if os.path.exists(os.path.join(d, "config.json"))]
    if existing and not (resume or overwrite):
        raise UserError(f"{existing[0]} already holds a run; pass --resume to continue it or --overwrite to replace it")
    if resume and existing and len(existing) < len(dirs):
        missing = [f"seed {s} ({d})" for s, d in zip(cfg.seeds, dirs) if d not in existing]
        raise UserError(
            f"cannot resume: {', '.join(missing)} is missing, and --resume continues every seed "
            "of the run together; the other seeds' files are untouched. Put the directory back, "
            "or train the missing seed on its own"
        )
    if resume and existing:
        for d in existing:
            _check_own_files(d)
        kept = work_without_checkpoint(existing)
        if kept:
            raise UserError(
                f"cannot resume: {kept} and no seed has a checkpoint to continue from, so --resume would train "
                "it again from step 0 over them; nothing was changed (to train it again, move the run away and "
                "run its command again)"
            )
    if resume:
        grow = []
        for d in existing:
            stored = rundir.read_json(os.path.join(d, "config.json"))
            old = dict(stored.get("config", {}))
            old.pop("out", None)
            old = Config.stored_run_key(old) or old  # fields added since the run: their defaults
            if extend and old != key and {**old, "steps": key["steps"]} == key and old["steps"] < key["steps"]:
                grow.append((d, stored))
            elif old != key:
                diff = sorted(k for k in set(old) | set(key) if old.get(k) != key.get(k))
                raise UserError(
                    f"{d} holds a different run (differs in {', '.join(diff)}); use --overwrite to replace it"
                )
        for d, stored in grow:  # after every seed was checked: all of them or none
            _extend_record(d, stored, cfg.steps)
    if overwrite:
        for d in existing:
            if os.path.islink(os.path.normpath(d)):  # the link goes, not the run it points to
                os.unlink(os.path.normpath(d))
            else:
                shutil.rmtree(d)
    for d, record in zip(dirs, records):
        try:
            os.makedirs(d, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the run directory {d!r}: {exc.strerror}") from None
        if not os.path.exists(os.path.join(d, "config.json")):
            rundir.write_json(os.path.join(d, "config.json"), record)
    return resume and len(existing) == len(dirs)


def _check_own_files(seed_dir: str) -> None:
    """A seed directory to resume holds its own files, readable: through a link, rows or checkpoints would be
    written elsewhere (``--overwrite`` removes links, not their targets); rows that are not text are one line
    here, before anything changes."""
    link = linked_file(seed_dir)
    if link == seed_dir:
        real = os.path.realpath(seed_dir)
        raise UserError(
            f"{seed_dir} is a symbolic link to {real}: resume the run where it is (coopac train --resume {real}); "
            "nothing was changed"
        )
    if link is not None:
        raise UserError(
            f"{link} is a symbolic link: a run writes only its own files (copy the target in its place); nothing "
            "was changed"
        )
    rundir.read_csv(os.path.join(seed_dir, "metrics.csv"))


def _extend_record(seed_dir: str, record: dict, steps: int) -> None:
    """Seed ``seed_dir``'s config.json (``record``) with the budget ``steps``, its earlier one kept under
    ``extended``; its done.json removed."""
    import time

    old = record["config"]["steps"]
    entry = {"from": old, "to": steps, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    extended = [*record.get("extended", []), entry]
    record = {**record, "config": {**record["config"], "steps": steps}, "extended": extended}
    rundir.write_json(os.path.join(seed_dir, "config.json"), record)
    done = os.path.join(seed_dir, "done.json")
    if os.path.exists(done):
        os.unlink(done)


def earlier_budgets(record: dict) -> set[int]:
    """The budgets (``steps``) a run had before ``--resume --steps`` extended it (its config.json)."""
    return {int(e["from"]) for e in record.get("extended", [])}


def linked_file(seed_dir: str) -> str | None:
    """The seed directory itself if it is a symbolic link (its lock, beside the link, would not be the run's),
    else the first of its own files and folders (and the entries of checkpoint/, replay/) that is one, or
    None."""
    if os.path.islink(os.path.normpath(seed_dir)):
        return seed_dir
    for sub in ("", "checkpoint", "replay"):
        here = os.path.join(seed_dir, sub)
        if sub and os.path.islink(here):
            return here
        if not os.path.isdir(here):
            continue
        for name in sorted(os.listdir(here)):
            if os.path.islink(os.path.join(here, name)):
                return os.path.join(here, name)
    return None


def work_without_checkpoint(dirs: list[str]) -> str | None:
    """Where no seed directory in ``dirs`` holds a checkpoint, what a start from step 0 would replace (the
    first seed with evaluation rows or a done.json, described); None where a checkpoint exists or nothing is
    there yet (a run killed before its first evaluation starts again in place). Committed evidence keeps its
    rows and no checkpoint, as does a ``--checkpoint-every 0`` run."""
    if any(ckpt.steps(os.path.join(d, "checkpoint")) for d in dirs):
        return None
    for d in dirs:
        rows = rundir.read_csv(os.path.join(d, "metrics.csv"))
        finished = os.path.exists(os.path.join(d, "done.json"))
        if rows or finished:
            last = f" (to step {rows[-1]['step']})" if rows else ""
            return f"{d} holds {'a finished run' if finished else 'a run'} with {len(rows)} evaluation rows{last}"
    return None


def how_to_continue(seeds: list[int], dirs: list[str]) -> str:
    """What continues a run stopped by an error or an interrupt: ``--resume`` where its seeds share a
    checkpoint (or none has one and nothing was evaluated yet: the resume starts again in place), else a
    restart with ``--overwrite``."""
    have = [set(ckpt.steps(os.path.join(d, "checkpoint"))) for d in dirs]
    if set.intersection(*have) or not (any(have) or work_without_checkpoint(dirs)):
        return f"coopac train --resume {dirs[0]}"
    missing = [str(s) for s, h in zip(seeds, have) if not h]
    which = f"seed {', '.join(missing)} has no checkpoint yet" if missing else "its seeds share no checkpoint"
    return f"the same command with --overwrite ({which}, so the run cannot be resumed)"


def intact_checkpoints(seeds: list[int], roots: list[str]) -> list[dict]:
    """Per seed, ``{step: (arrays, host, meta)}`` of the checkpoints under ``roots[s]`` that load; a damaged
    one is reported and passed over (the older one kept beside it is there for exactly that)."""
    found = []
    for seed, root in zip(seeds, roots):
        ckpt.clean_temporaries(root)
        loaded = {}
        for step in reversed(ckpt.steps(root)):
            try:
                loaded[step] = ckpt.load(root, step)
            except UserError as exc:
                print(f"coopac: warning: seed {seed}: {exc}; falling back to an older checkpoint", file=sys.stderr)
        found.append(loaded)
    return found


def resume_step(seeds: list[int], roots: list[str], intact: list[dict]) -> int | None:
    """The newest step every seed has intact, or None for a run killed before its first checkpoint (it starts
    again in the same directories). Refuses, changing nothing, where there is work but no common step."""
    common = set.intersection(*[set(x) for x in intact])
    if not common:
        if any(ckpt.steps(r) for r in roots):  # there is (or was) work to keep: never restart from step 0
            have = "; ".join(
                f"seed {s}: {', '.join(f'step-{t}' for t in sorted(x)) or 'none intact'}" for s, x in zip(seeds, intact)
            )
            raise UserError(
                f"cannot resume: no checkpoint that every seed has intact ({have}); nothing was "
                "changed; start again with --overwrite"
            )
        return None
    step = max(common)
    for seed, x in zip(seeds, intact):
        if max(x) > step:
            print(
                f"coopac: note: seed {seed} has a checkpoint at step {max(x)}, the other seeds only up to "
                f"{step}; every seed continues from {step} (seed {seed} recomputes its later steps exactly)",
                file=sys.stderr,
            )
    return step


def check_written_by(meta: dict, run_key: dict, root: str, budgets: frozenset[int] | set[int] = frozenset()) -> None:
    """The checkpoint's own record of its config and coopac version must match this run's (its ``steps`` may
    be one of the run's earlier ``budgets``)."""
    written = Config.stored_run_key(meta.get("config") or {})
    if written is not None and written.get("steps") in budgets:
        written = {**written, "steps": run_key["steps"]}
    if written != run_key:
        keys = set(written or {}) | set(run_key)
        changed = sorted(k for k in keys if (written or {}).get(k) != run_key.get(k)) if written else ["unrecorded"]
        raise UserError(
            f"checkpoint in {root} was written by a different config ({', '.join(changed[:4])}): config.json was "
            "edited after the run started; put it back to resume. The run is left as it is"
        )
    every, step = run_key.get("eval_every"), meta.get("t")
    if isinstance(every, int) and every > 0 and isinstance(step, int):
        ends = {b for b in {*budgets, run_key.get("steps")} if isinstance(b, int) and b <= step and b % every}
        made = step // every + len(ends)  # an evaluation at every multiple and at the end of each budget
        if meta.get("eval_index") != made:  # the count seeds the evaluation episodes: another count, other numbers
            raise UserError(
                f"checkpoint in {root} is damaged: it counts {meta.get('eval_index')!r} evaluations at step {step}, "
                f"where the run made {made}; the run is left as it is"
            )
    if meta.get("version") != __version__:
        raise UserError(
            f"checkpoint in {root} was written by coopac {meta.get('version')}, this is {__version__}: "
            "resume it with that version (pip install coopac==" + str(meta.get("version")) + "); the run is left "
            "as it is"
        )


def staged_arrays(staged: list[tuple], obs_dim: int, act_dim: int) -> dict[str, np.ndarray]:
    """N-Step's current episode (obs, action, reward, next obs, terminal) as five float64 arrays (float64
    holds the env's float64 observations and rewards exactly)."""
    widths = (obs_dim, act_dim, 1, obs_dim, 1)
    return {
        f"staged_{i}": np.array([tr[i] for tr in staged], np.float64).reshape(len(staged), width)
        for i, width in enumerate(widths)
    }


def staged_from(host: dict) -> list[tuple]:
    return [
        (
            host["staged_0"][i],
            host["staged_1"][i],
            float(host["staged_2"][i, 0]),
            host["staged_3"][i],
            bool(host["staged_4"][i, 0]),
        )
        for i in range(host["staged_0"].shape[0])
    ]


def jsonable(obj):
    """An env state (nested dicts, lists, NumPy arrays and scalars) as JSON, arrays tagged with their dtype."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__array__": obj.tolist(), "dtype": str(obj.dtype), "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def from_jsonable(obj):
    if isinstance(obj, dict):
        if "__array__" in obj:
            return np.array(obj["__array__"], dtype=obj["dtype"]).reshape(obj["shape"])
        return {k: from_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_jsonable(v) for v in obj]
    return obj
