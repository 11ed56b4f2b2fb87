"""Provenance of committed seeds made before coopac recorded it: ``segments.jsonl`` and ``replaced.json``,
derived from each seed's ``timing.csv``, ``config.json`` and the git history, every record marked
``"derived": true``.

    python benchmarks/derive_provenance.py benchmarks/results/mujoco/paper

* segments: a new process restarts ``timing.csv``'s ``wall_time`` clock, so each drop of it starts a segment
  (its first step is the evaluation before the drop, where the resumed checkpoint was, or 0); the first
  segment's machine and commit are ``config.json``'s, the later ones' were not recorded;
* replacements: every commit of the seed's ``metrics.csv`` whose rows differ from the previous commit's in a
  step both hold (``collect`` replaced them by a rerun from zero), with both runs' means over the final
  window of the steps both hold (``coopac.reproduce.replacement``).

A seed that already has a record (made by coopac since) is left as it is, and so is a seed still going: its
next segments are recorded by the coopac that resumes it (the report falls back to its config.json).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from coopac import reproduce, rundir


def derived_segments(seed_dir: str) -> list[dict]:
    timing = rundir.read_csv(os.path.join(seed_dir, "timing.csv"))
    versions = rundir.read_json(os.path.join(seed_dir, "config.json")).get("versions", {})
    segments: list[dict] = []
    for i, row in enumerate(timing):
        if i and float(row["wall_time"]) >= float(timing[i - 1]["wall_time"]):
            continue
        if segments:
            segments[-1]["last_step"] = int(timing[i - 1]["step"])
        first = int(timing[i - 1]["step"]) if i else 0
        segments.append(
            {"first_step": first, "last_step": None, "versions": versions if not i else {}, "derived": True}
        )
    if segments:
        segments[-1]["last_step"] = int(timing[-1]["step"])
    return segments


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, check=True).stdout


def derived_replacements(seed_dir: str) -> list[dict]:
    path = os.path.join(seed_dir, "metrics.csv")
    commits = _git("log", "--format=%H", "--reverse", "--", path).split()
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        old, new = os.path.join(tmp, "old"), os.path.join(tmp, "new")
        for d in (old, new):
            os.makedirs(d)
            rundir.write_json(os.path.join(d, "config.json"), {"config": {"eval_every": _eval_every(seed_dir)}})
        for before, after in zip(commits, commits[1:]):
            for d, commit in ((old, before), (new, after)):
                with open(os.path.join(d, "metrics.csv"), "w") as f:
                    f.write(_git("show", f"{commit}:{path}"))
                cfg = _git("show", f"{commit}:{os.path.join(seed_dir, 'config.json')}")
                with open(os.path.join(d, "config.json"), "w") as f:
                    f.write(cfg)
            rep = reproduce.replacement(old, new)
            if rep["first_difference"] is not None:
                out.append({**rep, "derived": True, "commit": after[:12]})
    return out


def _eval_every(seed_dir: str) -> int:
    return int(rundir.read_json(os.path.join(seed_dir, "config.json"))["config"]["eval_every"])


def main(roots: list[str]) -> int:
    for root in roots:
        for seed_dir in reproduce.seed_dirs(root):
            if not os.path.exists(os.path.join(seed_dir, "done.json")):
                continue
            if not os.path.exists(os.path.join(seed_dir, rundir.SEGMENTS)):
                segments = derived_segments(seed_dir)
                rundir.write_segments(seed_dir, segments)
                print(f"{seed_dir}: {len(segments)} segment(s) derived")
            if not os.path.exists(os.path.join(seed_dir, reproduce.REPLACED)):
                reps = derived_replacements(seed_dir)
                if reps:
                    rundir.write_json(os.path.join(seed_dir, reproduce.REPLACED), {"replacements": reps})
                    print(f"{seed_dir}: {len(reps)} replacement(s) derived from git")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
