"""The run plan: every name resolved once, the seed directories and their records, the options checked."""

import json
import os

import pytest
from conftest import small_config

from coopac import coop, methods, plan
from coopac.errors import UserError
from coopac.learner import Learner
from coopac.plan import RunOptions


def test_the_plan_resolves_names_layout_dirs_and_records(tmp_path):
    cfg = small_config(tmp_path, algo="darc", coop="I", seeds=[3, 5], pairs=2)  # DARC's default: 2 pairs
    p = plan.resolve(cfg)
    assert p.method is methods.get("darc") and p.variant is coop.get("I")
    assert p.cfg.pairs is None  # the default layout: one name per run
    assert (p.obs_dim, p.act_dim) == (3, 1)  # Pendulum-v1
    assert (p.learner.n_actors, p.learner.n_critics) == (2, 2)
    root = os.path.join(cfg.out, "Pendulum-v1", "darc-I")
    assert p.dirs == [os.path.join(root, "seed3"), os.path.join(root, "seed5")]
    assert [r["seed"] for r in p.records] == [3, 5]
    assert [{**r, "seed": None} for r in p.records] == [{**p.records[0], "seed": None}] * 2
    first = p.records[0]
    assert first["config"] == p.cfg.to_dict() and first["env_origin"] is None
    assert first["method"]["actors"] == 2 and first["variant"] == {"name": "I", "module": None}
    moved = plan.resolve(cfg, RunOptions(run_root=str(tmp_path / "elsewhere")))
    assert moved.options.run_root == str(tmp_path / "elsewhere") and p.options == RunOptions(max_memory=None)
    assert moved.dirs == [str(tmp_path / "elsewhere" / "seed3"), str(tmp_path / "elsewhere" / "seed5")]


def test_a_trainer_writes_the_plan_s_records_as_config_json(tmp_path):
    from coopac.train import Trainer

    trainer = Trainer(small_config(tmp_path, coop="II", seeds=[0, 1]), progress=False, tensorboard=False)
    try:
        assert trainer.dirs == trainer.plan.dirs
        for d, record in zip(trainer.dirs, trainer.plan.records):
            assert json.load(open(os.path.join(d, "config.json"))) == record
        assert trainer.records == trainer.plan.records
    finally:
        for lock in trainer.locks:
            lock.release()


def test_a_trainer_of_a_plan_runs_as_the_plan_s_options_say(tmp_path):
    from coopac.train import Trainer

    p = plan.build(small_config(tmp_path), RunOptions(stop_at=200, keep_checkpoints=1))
    with pytest.raises(TypeError, match="takes its options from the plan, not stop_at"):
        Trainer(p, stop_at=400)
    trainer = Trainer(p, progress=False, tensorboard=False)
    assert trainer.options is p.options
    assert trainer.run() == []  # stopped at 200 of 600: resumable, no done.json
    steps = [n for n in os.listdir(os.path.join(trainer.dirs[0], "checkpoint")) if n.startswith("step-")]
    assert trainer.t == 200 and steps == ["step-200"]


def test_a_plan_past_its_memory_limit_is_refused_before_anything_is_written(tmp_path):
    cfg = small_config(tmp_path)
    need = plan.resolve(cfg).memory["total"]
    with pytest.raises(UserError, match="more than --max-memory"):
        plan.build(cfg, RunOptions(max_memory=need - 1))
    assert not os.path.exists(cfg.out)
    assert plan.build(cfg, RunOptions(max_memory=need)).memory["total"] == need


@pytest.mark.parametrize(
    "options, message",
    [
        (RunOptions(stop_at=0), "--stop-at must be a positive step"),
        (RunOptions(stop_at=700), "past the run's budget"),
        (RunOptions(stop_at=300), "multiple of the checkpoint period"),
        (RunOptions(keep_checkpoints=0), "--keep-checkpoints must be a positive integer"),
        (RunOptions(track="mlflow"), "unknown --track 'mlflow'"),
        (RunOptions(video_every=300), "multiple of --eval-every"),
        (RunOptions(mirror="/tmp/m", keep_checkpoints=1), "--mirror needs --keep-checkpoints"),
    ],
)
def test_each_run_option_is_checked_against_the_config(tmp_path, options, message):
    cfg = small_config(tmp_path)  # 600 steps, evaluated and checkpointed every 200
    with pytest.raises(UserError, match=message):
        options.check(cfg)
    RunOptions(stop_at=400, video_every=0).check(cfg)  # a multiple of the period, within the budget


def test_an_extension_of_a_method_that_reads_its_budget_is_refused(tmp_path):
    readers = [m for m in methods.available() if methods.get(m).reads_budget]
    assert readers  # SW's schedule reads the budget
    cfg = small_config(tmp_path, algo=readers[0])
    with pytest.raises(UserError, match="reads the budget"):
        plan.build(cfg, RunOptions(extend_from=300))
    assert plan.build(small_config(tmp_path), RunOptions(extend_from=300)).cfg.steps == 600  # TD3 does not


def test_a_learner_given_a_variant_s_name_says_what_it_takes(tmp_path):
    cfg = small_config(tmp_path, coop="II")
    p = plan.resolve(cfg)
    with pytest.raises(TypeError, match="registered coopac.coop.Variant"):
        Learner(p.method, "II", p.cfg, p.obs_dim, p.act_dim, p.consts)
