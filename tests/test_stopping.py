"""Stopping early and resumably (``--stop-by``, SIGTERM): the deadline's forms, a stop between two checkpoints
that resumes to the numbers of one uninterrupted run, and a campaign that a scheduler's SIGTERM stops with the
rows of its running seed collected."""

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from coopac import checkpoint as ckpt
from coopac import stopping
from coopac.cli import main
from coopac.errors import UserError
from coopac.train import Trainer

NOON = dt.datetime(2026, 12, 18, 12, 0, 0).timestamp()  # local time


@pytest.mark.parametrize(
    "text, seconds",
    [("90m", 5400), ("2h30m", 9000), ("45s", 45), ("1h", 3600), ("13:25", 5100), ("12:00:30", 30), ("11:00", 82800)],
)
def test_deadline_as_a_duration_or_the_next_clock_time(text, seconds):
    assert stopping.parse_deadline(text, now=NOON) == NOON + seconds  # 11:00 has passed: tomorrow's


def test_deadline_as_an_iso_time_and_back():
    at = stopping.parse_deadline("2026-12-18T13:25:00+00:00", now=NOON)
    assert at == dt.datetime(2026, 12, 18, 13, 25, tzinfo=dt.timezone.utc).timestamp()
    assert stopping.parse_deadline("2026-12-18T13:25", now=NOON) == NOON + 5100  # naive: local time
    assert stopping.parse_deadline(stopping.iso(at), now=NOON) == at  # what a sweep passes on to its jobs
    # long past is a typo, refused; within the grace a sweep's job started at its deadline still parses it
    with pytest.raises(UserError, match="has passed"):
        stopping.parse_deadline(stopping.iso(at), now=at + stopping.PAST_GRACE + 1)
    assert stopping.parse_deadline(stopping.iso(at), now=at + stopping.PAST_GRACE - 1) == at


@pytest.mark.parametrize("text", ["soon", "", "25:00", "12:61", "90", "1d", "2026-13-01T00:00"])
def test_a_bad_deadline_is_one_line(text):
    with pytest.raises(UserError, match="--stop-by"):
        stopping.parse_deadline(text, now=NOON)


def test_stop_by_without_checkpoints_is_refused(make_config):
    with pytest.raises(UserError, match="--stop-by needs checkpoints"):
        Trainer(make_config(checkpoint_every=0), progress=False, tensorboard=False, stop_by=time.time() + 60)


class Clock:
    """``time.time`` for coopac.stopping only: one second per call, so a deadline falls on a known step."""

    def __init__(self):
        self.now = 0.0

    def time(self):
        self.now += 1.0
        return self.now


def test_a_deadline_between_checkpoints_resumes_to_the_numbers_of_one_run(make_config, tmp_path, monkeypatch):
    """The loop asks the clock once before each step: with a deadline at 333 s the run stops after step 332,
    between the checkpoints at 200 and 400; it checkpoints that step, and the resumed run ends with the
    metrics and the networks of a run never stopped."""
    kw = dict(steps=600, warmup=100, eval_every=200, eval_episodes=1)
    ref = Trainer(make_config(out=str(tmp_path / "ref"), **kw), progress=False, tensorboard=False)
    ref_records = ref.run()
    monkeypatch.setattr(stopping, "time", Clock())
    cut = Trainer(make_config(out=str(tmp_path / "cut"), **kw), progress=False, tensorboard=False, stop_by=333.0)
    assert cut.run() == [] and (cut.t, cut.stopped) == (332, "deadline")
    root = os.path.join(cut.dirs[0], "checkpoint")
    assert ckpt.steps(root) == [200, 332] and not os.path.exists(os.path.join(cut.dirs[0], "done.json"))
    monkeypatch.undo()
    again = Trainer(make_config(out=str(tmp_path / "cut"), **kw), resume=True, progress=False, tensorboard=False)
    assert (again.run()[0]["final_return"], again.stopped) == (ref_records[0]["final_return"], None)
    read = lambda d: open(os.path.join(d, "metrics.csv")).read()  # noqa: E731
    assert read(again.dirs[0]) == read(ref.dirs[0])
    got, _, _ = ckpt.load(root, 600)
    want, _, _ = ckpt.load(os.path.join(ref.dirs[0], "checkpoint"), 600)
    assert got.keys() == want.keys() and all(np.array_equal(got[k], want[k]) for k in want)


def test_a_deadline_already_past_does_no_step(make_config, tmp_path):
    cfg = make_config(out=str(tmp_path), steps=400, warmup=100, eval_every=200, eval_episodes=1)
    first = Trainer(cfg, progress=False, tensorboard=False, stop_at=200)
    first.run()
    again = Trainer(cfg, resume=True, progress=False, tensorboard=False, stop_by=time.time() - 1)
    assert again.run() == [] and (again.t, again.stopped) == (200, "deadline")
    assert ckpt.steps(os.path.join(again.dirs[0], "checkpoint")) == [200]  # nothing new to keep


def test_a_sweep_past_its_deadline_starts_no_job(tmp_path, capsys):
    rc = main(
        ["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--coop", "none,II", "--steps", "400", "--warmup", "100"]
        + ["--out", str(tmp_path), "--no-progress", "--stop-by", stopping.iso(time.time() - 5)]
    )
    out = capsys.readouterr().out
    assert rc == 0 and out.count("not started") == 2 and "0/2 jobs done, 0 failed, 2 to resume" in out
    assert not os.path.exists(tmp_path / "Pendulum-v1")


@pytest.mark.slow
def test_sigterm_to_a_campaign_checkpoints_its_job_and_collects_the_rows(tmp_path):
    """What a scheduler does before it preempts a machine: SIGTERM to ``coopac reproduce run``. The job
    checkpoints the step it reached, the seed's rows so far are collected, and the same command resumes it."""
    argv = [sys.executable, "-m", "coopac", "reproduce", "run", "paper", "--cells", "sw:HalfCheetah", "--coops"]
    argv += ["none", "--seeds", "0", "--steps", "2000", "--warmup", "100", "--eval-every", "100"]
    argv += ["--eval-episodes", "1", "--hidden", "16,16", "--batch-size", "16", "--workers", "1"]
    argv += ["--runs", "runs/paper", "--results", "results"]  # overrides: an experiment of its own
    run_root = tmp_path / "runs" / "paper" / "HalfCheetah-v5" / "sw" / "seed0"
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    limit = time.time() + 300
    while 300 not in ckpt.steps(str(run_root / "checkpoint")) and time.time() < limit:
        assert proc.poll() is None, proc.stdout.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    assert "paused HalfCheetah-v5__sw__s0" in out and "0/1 jobs done, 0 failed, 1 to resume" in out
    log = (tmp_path / "runs" / "paper" / ".sweep" / "logs" / "HalfCheetah-v5__sw__s0.log").read_text()
    step = int(log.split("stopped at step ")[1].split()[0])
    assert "(SIGTERM)" in log and 300 <= step < 2000 and max(ckpt.steps(str(run_root / "checkpoint"))) == step
    seed = tmp_path / "results" / "paper" / "HalfCheetah-v5" / "sw" / "seed0"
    assert sorted(os.listdir(seed)) == ["config.json", "metrics.csv", "segments.jsonl", "timing.csv"]  # no done.json
    assert len((seed / "metrics.csv").read_text().splitlines()) == 1 + step // 100
    again = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "1/1 jobs done" in again.stdout, again.stdout + again.stderr
    assert json.loads((seed / "done.json").read_text())["steps"] == 2000
