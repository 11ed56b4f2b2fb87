"""--preset: paper (the defaults), native (each baseline's own settings), quick (a small budget); an explicit
flag always wins and config.json records the preset and the values."""

import json
import os

import pytest

from coopac import presets
from coopac.cli import main
from coopac.config import Config
from coopac.errors import UserError
from coopac.sweep import build_jobs


def test_paper_is_the_defaults_and_native_follows_each_baseline():
    assert presets.apply(Config(algo="darc"), set()) == Config(algo="darc")
    darc = presets.apply(Config(algo="darc", preset="native"), {"batch_size"})
    assert (darc.hidden, darc.batch_size, darc.target_period, darc.lr_actor, darc.eval_every) == (
        [400, 300],
        256,
        1,
        1e-3,
        5000,
    )  # batch_size given explicitly: the default stays
    sw = presets.apply(Config(algo="sw", preset="native"), set())
    assert (sw.lr_actor, sw.warmup, sw.eval_every, sw.target_period) == (3e-4, 25_000, 1000, 2)
    assert presets.apply(Config(algo="cal", preset="native"), set()).gamma == 0.98
    assert presets.apply(Config(algo="mc", preset="native"), set()) == Config(algo="mc", preset="native")


def test_quick_scales_to_the_budget():
    q = presets.apply(Config(preset="quick", steps=3000), {"steps"})
    assert (q.steps, q.warmup, q.eval_every, q.eval_episodes) == (3000, 300, 150, 5)
    q = presets.apply(Config(preset="quick"), set())
    assert (q.steps, q.warmup, q.eval_every) == (20_000, 2000, 1000)
    q = presets.apply(Config(preset="quick", warmup=50, steps=3000), {"steps", "warmup"})
    assert q.warmup == 50


def test_unknown_preset_is_one_line():
    with pytest.raises(UserError, match="unknown --preset 'fast'; choose one of paper, native, quick"):
        presets.apply(Config(preset="fast"), set())


def test_sweep_jobs_take_their_own_algos_native_values(tmp_path):
    jobs = build_jobs(
        Config(preset="native", out=str(tmp_path)),
        ["Hopper-v5"],
        ["td3", "darc"],
        ["none"],
        False,
        explicit={"preset", "lr_critic"},
    )
    by_algo = {j.cfg.algo: j.cfg for j in jobs}
    assert by_algo["td3"].hidden == [256, 256] and by_algo["darc"].hidden == [400, 300]
    assert by_algo["td3"].lr_actor == 3e-4 and by_algo["td3"].lr_critic == 1e-3  # lr_critic was explicit


def test_train_records_the_preset_and_an_explicit_flag_wins(tmp_path, capsys):
    assert (
        main(
            [
                "train",
                "--algo",
                "td3",
                "--env",
                "Pendulum-v1",
                "--steps",
                "400",
                "--preset",
                "quick",
                "--eval-every",
                "200",
                "--eval-episodes",
                "1",
                "--hidden",
                "16,16",
                "--batch-size",
                "16",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--no-tensorboard",
            ]
        )
        == 0
    )
    cfg = json.load(open(os.path.join(tmp_path, "Pendulum-v1", "td3", "seed0", "config.json")))["config"]
    assert (cfg["preset"], cfg["warmup"], cfg["eval_every"], cfg["eval_episodes"]) == ("quick", 40, 200, 1)
    assert (
        main(["train", "--algo", "td3", "--env", "Pendulum-v1", "--steps", "3000", "--out", str(tmp_path / "x")]) == 2
    )
    assert "--preset quick" in capsys.readouterr().err
