"""``coopac reproduce``: the paper's cells as data, selections, collecting evidence, status, and (slow) a tiny
cell run locally and on local Ray."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import TINY_RUN, small_flags

from coopac import reproduce, rundir
from coopac.config import Config
from coopac.errors import StorageError, UserError


def test_the_paper_campaign_holds_every_cell_of_both_tables():
    cells = set(reproduce.CAMPAIGNS["paper"].cells)
    # Table 1: nine methods (TD3 is not one) x none/I/II x four tasks; Table 2 adds CAL's and MC's ablations
    assert len(reproduce.paper_cells((1,))) == 9 * 3 * 4 and len(cells) == 9 * 3 * 4 + 2 * 2 * 4
    assert ("HalfCheetah-v5", "sw", "II") in cells and ("Ant-v5", "mc", "critic") in cells
    assert not any(algo == "td3" for _, algo, _ in cells)


def test_stages_run_base_and_II_before_I():
    jobs = reproduce.select(reproduce.CAMPAIGNS["paper"], cells="sw:HalfCheetah")
    assert [(c, s) for _, _, c, s in jobs[:4]] == [("none", 0), ("II", 0), ("none", 1), ("II", 1)]
    assert [(c, s) for _, _, c, s in jobs[10:]] == [("I", s) for s in range(5)]


def test_list_names_every_campaign_and_the_published_cells():
    text = reproduce.list_text()
    assert "paper: 620 jobs (124 configurations x seeds 0-4)" in text  # 9x3x4 + 2x2x4 cells, 5 seeds
    assert "td3-paper-100k: 5 jobs (1 configuration x seeds 0-4)" in text
    assert all(f"{name}: " in text for name in reproduce.CAMPAIGNS)
    # Table 1's SW row and Table 2's ablations, with the published mean and std
    assert "table 1     sw II     HalfCheetah 12092±442" in text
    assert "table 2     mc critic" in text and "table 2    cal actor" in text


def test_selections():
    paper = reproduce.CAMPAIGNS["paper"]
    one = reproduce.select(paper, cells="sw:HalfCheetah")
    assert sorted(one) == sorted(("HalfCheetah-v5", "sw", c, s) for c in ("none", "I", "II") for s in range(5))
    t2 = reproduce.select(paper, tables="2", envs="Hopper", seeds="0")
    assert sorted((a, c) for _, a, c, _ in t2) == sorted(
        (a, c) for a in ("cal", "mc") for c in ("I", "actor", "critic")
    )
    assert {c for _, _, c, _ in reproduce.select(paper, rows="darc", coops="none,II")} == {"none", "II"}
    with pytest.raises(UserError, match="METHOD:ENV"):
        reproduce.select(paper, cells="sw:Cheetah")
    with pytest.raises(UserError, match="--table"):
        reproduce.select(paper, tables="3")
    with pytest.raises(UserError, match="keeps none"):
        reproduce.select(paper, rows="td3")


def test_campaign_flags_are_the_seed_protocol():
    cfg = reproduce.base_config(reproduce.CAMPAIGNS["paper"], "runs/x")
    assert (cfg.steps, cfg.warmup, cfg.eval_every, cfg.eval_episodes, cfg.hidden, cfg.batch_size) == (
        1_000_000,
        10_000,
        10_000,
        10,
        [256, 256],
        256,
    )
    assert (cfg.lr_actor, cfg.lr_critic, cfg.out) == (1e-3, 1e-3, "runs/x")


def _job(runs, seed=0, **kw):
    """A job of a tiny campaign's cell: SW on env "E", 30 steps, an evaluation every 10."""
    from coopac.sweep import Job

    return Job(
        Config(**{"env": "E", "algo": "sw", "steps": 30, "warmup": 0, "eval_every": 10, **kw}, seeds=[seed], out=runs)
    )


def _seed(root, rel, rows, done=False, out="/machine/runs", **cfg):
    """A seed directory as a run of ``_job(**cfg)`` leaves it (config.json, metrics.csv, timing.csv)."""
    d = os.path.join(root, rel)
    os.makedirs(os.path.join(d, "checkpoint", "step-10"))
    record = _job(out, **cfg).cfg.to_dict()
    json.dump({"config": {**record, "out": out}, "seed": 0}, open(os.path.join(d, "config.json"), "w"))
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write("step,return_mean\n" + "".join(f"{s},{r}\n" for s, r in rows))
    open(os.path.join(d, "timing.csv"), "w").write("step,sps,eval_seconds,wall_time\n")
    if done:
        open(os.path.join(d, "done.json"), "w").write("{}")
    return d


def test_collect_keeps_evidence_and_no_machine_path(tmp_path):
    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    _seed(runs, "E/sw/seed0", [(10, 1.0), (20, 2.0), (30, 3.0)], done=True)
    _seed(runs, "E/sw/seed1", [(10, 5.0)])  # still running
    _seed(runs, "E/sw/seed2", [])  # started, stopped before its first evaluation: nothing to keep
    assert reproduce.collect(runs, results) == [("E/sw/seed0", True), ("E/sw/seed1", False)]
    assert not os.path.exists(os.path.join(results, "E", "sw", "seed2"))
    for seed, files in (
        ("seed0", {"config.json", "metrics.csv", "timing.csv", "done.json"}),
        ("seed1", {"config.json", "metrics.csv", "timing.csv"}),
    ):
        d = os.path.join(results, "E", "sw", seed)
        assert set(os.listdir(d)) == files  # no checkpoint
        assert json.load(open(os.path.join(d, "config.json")))["config"]["out"] == "."
    # seed 1 restarted from zero elsewhere: its first rows equal the evidence, which is kept until passed
    _seed(runs + "2", "E/sw/seed1", [(10, 5.0)])
    notes = []
    d1 = os.path.join(results, "E", "sw", "seed1", "metrics.csv")
    open(d1, "a").write("20,6.0\n")
    assert reproduce.collect(runs + "2", results, notes) == []
    assert "reproduced the first 1 of 2 collected evaluation(s) exactly" in notes[0]
    assert open(d1).read().endswith("20,6.0\n")
    _seed(runs + "3", "E/sw/seed1", [(10, 5.5)])
    reproduce.collect(runs + "3", results, notes)
    assert "DIFFERS" in notes[1] and "step 10" in notes[1] and open(d1).read().endswith("20,6.0\n")
    assert not os.path.exists(os.path.join(results, "E", "sw", "seed1", "replaced.json"))
    # a rerun that differs and has passed the evidence replaces it, and says what it replaced: the steps both
    # hold are 10-20, their final window (the last 10 steps) the evaluation at 20: 6.0 replaced, 7.0 now
    _seed(runs + "4", "E/sw/seed1", [(10, 5.5), (20, 7.0), (30, 8.0)])
    open(os.path.join(runs + "4", "E/sw/seed1", "segments.jsonl"), "w").write('{"first_step": 0}\n')
    reproduce.collect(runs + "4", results, notes)
    assert "replaced" in notes[2] and open(d1).read().endswith("30,8.0\n")
    seed1 = os.path.join(results, "E", "sw", "seed1")
    (rep,) = json.load(open(os.path.join(seed1, "replaced.json")))["replacements"]
    assert rep == {
        "first_difference": 10,
        "replaced_evaluations": 2,
        "replaced_cpu": None,
        "common_horizon": 20,
        "window": [20, 20],
        "replaced_window_mean": 6.0,
        "new_window_mean": 7.0,
        "derived": False,
    }
    assert open(os.path.join(seed1, "segments.jsonl")).read() == '{"first_step": 0}\n'  # collected with the rows


def test_collect_from_a_missing_run_root_is_an_error(capsys, tmp_path):
    from coopac.cli import main

    results = tmp_path / "results"
    args = ["reproduce", "collect", "paper", "--cells", "sw:HalfCheetah", "--runs", str(tmp_path / "typo"), "--results"]
    assert main([*args, str(results)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopac: error: --runs") and "no such run root" in err and "\n" not in err
    assert not results.exists()


def test_learning_rate_and_time_left_by_hand(tmp_path):
    timing = [
        {"step": 10, "sps": 1000.0, "eval_seconds": 0.0},  # warm-up: left out
        {"step": 20, "sps": 5.0, "eval_seconds": 1.0},  # 10 steps in 2 + 1 s
        {"step": 30, "sps": 10.0, "eval_seconds": 2.0},
    ]  # 10 steps in 1 + 2 s
    assert reproduce.learning_rate(timing, warmup=10) == pytest.approx(20 / 6)
    rows = [
        reproduce.SeedStatus("a", 100, 40, 1.0, 2.0, "running"),
        reproduce.SeedStatus("b", 100, 100, 1.0, 4.0, "done"),
    ]
    assert [r.seconds_left for r in rows] == [30.0, 0.0]
    # rows collected from another machine, no checkpoint here: the whole budget is left
    assert reproduce.SeedStatus("c", 100, 40, 1.0, 2.0, "elsewhere").seconds_left == 50.0


def test_status_tells_a_seed_that_restarts_from_zero(tmp_path):
    """A seed whose rows are only in the evidence (collected on another machine, no checkpoint in the run
    root) is 'elsewhere' and counts its whole budget; one stopped in the run root resumes from its rows."""
    from coopac.sweep import Job

    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    for rel in ("E/sw/seed0", "E/sw/seed1"):
        d = _seed(results, rel, [(10, 1.0), (20, 2.0)])
        open(os.path.join(d, "timing.csv"), "a").write("10,1.0,0.0,10.0\n20,1.0,0.0,20.0\n")
    shutil.copytree(os.path.join(results, "E/sw/seed1"), os.path.join(runs, "E/sw/seed1"))
    jobs = [Job(Config(env="E", algo="sw", seeds=[s], steps=30, warmup=0, eval_every=10, out=runs)) for s in (0, 1)]
    rows, total = reproduce.status(jobs, 1, runs, results)
    assert [(r.state, r.done, r.seconds_left) for r in rows] == [("elsewhere", 20, 30.0), ("stopped", 20, 10.0)]
    assert total == 40.0
    assert "restarts from 0" in reproduce.status_text(rows, total, 1)
    # the seed elsewhere was made on another kind of CPU: its rerun here cannot reproduce its rows, and says so
    cfg = os.path.join(results, "E/sw/seed0/config.json")
    json.dump({**json.load(open(cfg)), "versions": {"cpu": "x86_64-avx2"}}, open(cfg, "w"))
    rows, _ = reproduce.status(jobs, 1, runs, results)
    assert [r.made_on for r in rows] == ["x86_64-avx2", None]
    other = reproduce.status_text(rows, total, 1, here="x86_64-avx512").splitlines()[-1]
    assert other.startswith("  E__sw__s0: made on x86_64-avx2, this machine is x86_64-avx512")
    assert "made on" not in reproduce.status_text(rows, total, 1, here="x86_64-avx2")


def test_status_assumes_a_new_seed_runs_at_its_variants_median_rate(tmp_path):
    from coopac.sweep import Job

    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    for seed, sps in ((0, 0.01), (1, 0.03), (2, 0.05)):  # seed 2 is another variant (sw-I)
        d = _seed(
            runs, f"E/sw{'-I' * (seed == 2)}/seed{seed}", [(10, 1.0)], warmup=10, coop="I" if seed == 2 else "none"
        )
        open(os.path.join(d, "timing.csv"), "a").write(f"10,{sps},0.0,1.0\n20,{sps},0.0,2.0\n")

    def job(seed, coop="none"):
        return Job(Config(env="E", algo="sw", coop=coop, seeds=[seed], steps=30, warmup=10, eval_every=10, out=runs))

    rows, total = reproduce.status([job(0), job(1), job(2, "I"), job(3), job(4, "I")], 2, runs, results)
    # seeds 0-2 at their own rates (their one learning interval's), 20 steps left; new seed 3 at the median of
    # sw's two (0.02 steps/s), new seed 4 at sw-I's one (0.05); 30 steps each
    assert [r.rate for r in rows[:3]] == pytest.approx([0.01, 0.03, 0.05]) and rows[3].rate is rows[4].rate is None
    assert [r.assumed for r in rows[3:]] == pytest.approx([0.02, 0.05]) and {r.assumed for r in rows[:3]} == {None}
    assert [r.seconds_left for r in rows] == pytest.approx([2000, 2000 / 3, 400, 1500, 600])
    # greedy, in run order, on 2 workers: 2000 + 600 on the first, 2000/3 + 400 + 1500 on the second
    assert total == pytest.approx(2600)
    text = reproduce.status_text(rows, total, 2).splitlines()
    assert text[1].endswith(" 33 min") and text[4].endswith(" ~25 min") and text[5].endswith(" ~10 min")
    assert any(line.startswith("~: no rate of its own yet") for line in text)


def test_status_checks_a_rerun_from_zero_against_the_collected_rows(tmp_path):
    """A seed restarted from zero in the run root, still behind its collected rows: status says whether the
    rows both hold are equal so far (bit-exact resume says they are); a rerun that passed them says nothing."""
    from coopac.sweep import Job

    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    _seed(results, "E/sw/seed0", [(10, 1.0), (20, 2.0), (30, 3.0)])
    job = Job(Config(env="E", algo="sw", seeds=[0], steps=30, warmup=0, eval_every=10, out=runs))
    for rows, note in (
        ([(10, 1.0), (20, 2.0)], "rerun reproduced the first 2 of 3 collected evaluation(s) exactly"),
        ([(10, 1.0), (20, 2.5)], "rerun DIFFERS from the collected rows at step 20"),
        ([(10, 1.0), (20, 2.0), (30, 3.0)], ""),
    ):
        shutil.rmtree(runs, ignore_errors=True)
        _seed(runs, "E/sw/seed0", rows)
        (s,), _ = reproduce.status([job], 1, runs, results)
        assert (s.state, s.done) == ("stopped", rows[-1][0])
        assert s.rerun.startswith(note) and bool(s.rerun) == bool(note)
        text = reproduce.status_text([s], None, 1).splitlines()
        assert (text[-1] == f"E__sw__s0: {s.rerun}") == bool(note)


def _cli(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "coopac", "reproduce", *argv], capture_output=True, text=True, cwd=cwd)


CELL = ["--cells", "sw:HalfCheetah", "--coops", "none", "--seeds", "0"]
TINY = [*CELL, *small_flags(False, **TINY_RUN), "--workers", "1"]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["local", "ray"])
def test_reproduce_runs_a_tiny_cell(tmp_path, backend):
    if backend == "ray":
        pytest.importorskip("ray")
    # overrides of the protocol without a run root and evidence of their own: refused, nothing written
    refused = _cli("run", "paper", *TINY, "--backend", backend, cwd=tmp_path)
    assert refused.returncode == 2 and "change campaign 'paper''s protocol" in refused.stderr
    assert os.listdir(tmp_path) == []
    proc = _cli("run", "paper", *TINY, "--smoke", "--backend", backend, cwd=tmp_path)  # a smoke test of its own
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert sorted(os.listdir(tmp_path / "results")) == ["paper-smoke"] and os.listdir(tmp_path / "runs") == [
        "paper-smoke"
    ]
    seed = tmp_path / "results" / "paper-smoke" / "HalfCheetah-v5" / "sw" / "seed0"
    assert sorted(os.listdir(seed)) == ["config.json", "done.json", "metrics.csv", "segments.jsonl", "timing.csv"]
    assert json.loads((seed / "config.json").read_text())["config"]["out"] == "."
    assert len((seed / "metrics.csv").read_text().splitlines()) == 1 + 3
    status = _cli("status", "paper", *CELL, *small_flags(False, **TINY_RUN), "--smoke", cwd=tmp_path)
    assert "HalfCheetah-v5__sw__s0" in status.stdout and "1 done" in status.stdout, status.stdout + status.stderr
    again = _cli("run", "paper", *TINY, "--smoke", cwd=tmp_path)  # nothing left to do
    assert again.returncode == 0 and "0 to run" in again.stdout


def test_status_sums_each_cells_core_hours_and_says_which_segments_reproduce_here(tmp_path):
    """timing.csv's wall_time restarts with every process: a seed's seconds are the sum of each segment's
    last wall_time; a cell's core-hours the sum over its seeds (one core per job). A segment reproduces here
    bit for bit where its recorded CPU kind and count are this machine's."""
    from coopac.sweep import Job

    assert reproduce.timed_seconds([{"wall_time": w} for w in ("100", "200", "50", "150", "x")]) == 350.0
    assert reproduce.timed_seconds([]) == 0.0
    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    for seed, walls in ((0, (1800, 3600)), (1, (900, 1800, 900))):
        d = _seed(runs, f"E/sw/seed{seed}", [(10, 1.0)])
        open(os.path.join(d, "timing.csv"), "a").write(
            "".join(f"{10 * (k + 1)},1.0,0.0,{w}\n" for k, w in enumerate(walls))
        )
    seg = lambda cpu, cpus=2: {"versions": {"cpu": cpu, "cpus": cpus}}  # noqa: E731
    rundir.write_segments(os.path.join(runs, "E/sw/seed0"), [seg("x86_64-avx512"), seg("x86_64-avx2")])
    rundir.write_segments(os.path.join(runs, "E/sw/seed1"), [seg("x86_64-avx512"), {"versions": {}}])
    jobs = [Job(Config(env="E", algo="sw", seeds=[s], steps=30, warmup=0, eval_every=10, out=runs)) for s in (0, 1)]
    rows, total = reproduce.status(jobs, 1, runs, results)
    assert [r.seconds for r in rows] == [3600.0, 2700.0]  # 3600; 1800 + 900
    here = [reproduce.reproducible_here(r.segments, "x86_64-avx512", 2) for r in rows]
    assert here == ["1 of 2", "1 of 2?"]
    assert reproduce.reproducible_here([seg("x86_64-avx512")], "x86_64-avx512", 2) == "all"
    assert reproduce.reproducible_here([seg("x86_64-avx512")], "x86_64-avx512", 1) == "none"  # another count
    text = reproduce.status_text(rows, total, 1, here="x86_64-avx512", cpus=2).splitlines()
    assert "core-hours so far (timing.csv, one core per job): 1.8 in all" in text
    assert any(line.split() == ["E", "sw", "1.8", "over", "2", "seed(s)"] for line in text)
    assert text[1].split()[-6:-2] == ["1.00", "1", "of", "2"] and text[2].split()[-6:-2] == ["0.75", "1", "of", "2?"]
    assert text[1].split()[-2:] == text[2].split()[-2:] == ["0", "min"]  # stopped at 10 of 30 steps, 20 left


def test_status_and_collect_say_one_line_where_they_raised(tmp_path, monkeypatch, capsys):
    """A metrics.csv whose last row is not numeric is read up to it (as the report reads it); collect into a
    --results that is a file, or onto a read-only disk, is one line and leaves the evidence as it was."""
    import errno

    from coopac.sweep import Job

    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    d = _seed(runs, "E/sw/seed0", [(10, 1.0), (20, 2.0)])
    open(os.path.join(d, "metrics.csv"), "a").write("30,garbage\n")
    job = Job(Config(env="E", algo="sw", seeds=[0], steps=30, warmup=0, eval_every=10, out=runs))
    (s,), _ = reproduce.status([job], 1, runs, results)
    assert (s.done, s.last_return) == (20, 2.0)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(UserError, match="--results .* is a file, not a directory"):
        reproduce.collect(runs, str(afile))
    assert afile.read_text() == "x"
    reproduce.collect(runs, results)
    before = open(os.path.join(results, "E/sw/seed0/metrics.csv")).read()
    open(os.path.join(d, "metrics.csv"), "a").write("30,3.0\n")

    def read_only(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", dst)

    monkeypatch.setattr(reproduce.shutil, "copyfile", read_only)
    with pytest.raises(StorageError, match="cannot write the evidence to .*metrics.csv.tmp: Read-only file system$"):
        reproduce.collect(runs, results)
    assert open(os.path.join(results, "E/sw/seed0/metrics.csv")).read() == before


def test_a_seed_of_another_configuration_is_never_the_campaigns(tmp_path, capsys):
    """A seed trained with overrides (1200 steps) planted in a campaign's run root and evidence: status
    flags it FOREIGN and counts its whole budget, collect does not file it, and run refuses to start beside
    it; nothing of the evidence changes. The campaign's own seed is collected as before."""
    from coopac.cli import main

    runs, results = str(tmp_path / "runs"), str(tmp_path / "results")
    job, other = _job(runs, 0), _job(runs, 1)
    _seed(runs, "E/sw/seed0", [(10, 1.0), (20, 2.0), (30, 3.0)], done=True)  # the campaign's own
    _seed(runs, "E/sw/seed1", [(600, 1.0), (1200, 2.0)], done=True, steps=1200)  # a tiny run's, planted
    notes: list = []
    assert reproduce.collect(runs, results, notes, [job, other]) == [("E/sw/seed0", True)]
    assert notes == ["E/sw/seed1: not collected, another configuration than the campaign's: steps 1200 (campaign: 30)"]
    assert not os.path.exists(os.path.join(results, "E/sw/seed1"))
    assert reproduce.finished(job, runs, results) and not reproduce.finished(other, runs, results)
    rows, _ = reproduce.status([job, other], 1, runs, results)
    assert [(r.state, r.steps_left) for r in rows] == [("done", 0), ("foreign", 30)]
    text = reproduce.status_text(rows, None, 1)
    assert "E__sw__s1: FOREIGN, recorded with another configuration: steps 1200 (campaign: 30)" in text
    assert "1 done, 0 running, 0 stopped, 1 foreign, 0 new" in text
    shutil.copytree(os.path.join(runs, "E/sw/seed1"), os.path.join(results, "E/sw/seed1"))  # planted in the evidence
    assert reproduce.foreign_seeds([other], runs, results) == [
        f"E__sw__s1 in the {where} ({d}): steps 1200 (campaign: 30)"
        for where, d in (("run root", other.dirs[0]), ("evidence", os.path.join(results, "E/sw/seed1")))
    ]
    # the command line: a protocol override lands nowhere without --runs and --results of its own
    rc = main(
        [
            "reproduce",
            "run",
            "coop-td3-100k",
            "--cells",
            "td3:Hopper",
            "--coops",
            "none",
            "--seeds",
            "0",
            "--steps",
            "1200",
            "--runs",
            runs,
        ]
    )
    assert rc == 2 and "--steps changes campaign 'coop-td3-100k''s protocol" in capsys.readouterr().err


def test_run_refuses_to_start_beside_a_seed_of_another_configuration(tmp_path, capsys):
    from coopac.cli import main

    runs, results = tmp_path / "runs", tmp_path / "results"
    sel = ["--cells", "td3:Hopper", "--coops", "none", "--seeds", "0", "--runs", str(runs), "--results", str(results)]
    c = reproduce.campaign("coop-td3-100k")
    (job,) = reproduce.build_jobs(
        c, reproduce.select(c, cells="td3:Hopper", coops="none", seeds="0"), reproduce.base_config(c, str(runs))
    )
    planted = dataclasses.replace(job.cfg, steps=1200).to_dict()
    os.makedirs(job.dirs[0])
    json.dump({"config": planted, "seed": 0}, open(os.path.join(job.dirs[0], "config.json"), "w"))
    before = open(os.path.join(job.dirs[0], "config.json")).read()
    assert main(["reproduce", "run", "coop-td3-100k", *sel]) == 2
    err = capsys.readouterr().err
    assert "seed directories of another configuration than the campaign's: Hopper-v5__td3__s0 in the run root" in err
    assert "steps 1200 (campaign: 100000)" in err
    assert (
        os.listdir(job.dirs[0]) == ["config.json"] and open(os.path.join(job.dirs[0], "config.json")).read() == before
    )
    assert not results.exists()
