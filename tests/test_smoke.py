"""Every method x every coop variant trains a few hundred steps on Hopper-v5 and writes its run directory.

Actor and targets update on every iteration (``actor_delay=1``, ``target_period=1``): one compiled step per
configuration, the one that holds every part of the update (the critic-only step of a delayed schedule is
that step less its actor and target parts, run by the learner, resume and reference tests).

The fast tier trains a covering set: every method once, every variant with two methods (variant k of
method k, round robin; N-Step meets Implementation II, the one combination of two auxiliary nets). The
other 40 combinations are marked slow: each is a compiled program of its own (about 7 s cold), and the
full suite trains all 50."""

import csv
import os

import numpy as np
import pytest

from coopac import methods
from coopac.coop import BUILT_IN
from coopac.train import Trainer

COVERING = [(algo, BUILT_IN[i % len(BUILT_IN)]) for i, algo in enumerate(methods.ALGOS)]
COMBINATIONS = [
    pytest.param(algo, coop, id=f"{algo}-{coop}", marks=() if (algo, coop) in COVERING else pytest.mark.slow)
    for algo in methods.ALGOS
    for coop in BUILT_IN
]


def test_the_fast_tier_covers_every_method_and_every_variant():
    assert {a for a, _ in COVERING} == set(methods.ALGOS)
    assert all(sum(c == coop for _, c in COVERING) >= 2 for coop in BUILT_IN)
    assert ("nstep", "II") in COVERING


@pytest.mark.parametrize("algo, coop", COMBINATIONS)
def test_method_with_coop_variant_on_hopper(make_config, algo, coop):
    cfg = make_config(
        algo=algo,
        coop=coop,
        env="Hopper-v5",
        steps=160,
        warmup=60,
        eval_every=80,
        eval_episodes=1,
        batch_size=16,
        hidden=[16, 16],
        value_hidden=[16, 16],
        actor_delay=1,
        target_period=1,
    )
    trainer = Trainer(cfg, progress=False, tensorboard=False)
    records = trainer.run()
    d = trainer.dirs[0]
    for name in ("config.json", "metrics.csv", "done.json", "checkpoint"):
        assert os.path.exists(os.path.join(d, name))
    rows = list(csv.DictReader(open(os.path.join(d, "metrics.csv"))))
    assert [r["step"] for r in rows] == ["80", "160"]
    n = trainer.learner.n_actors
    expected_pairs = {"none": methods.get(algo).resolved(trainer.consts).actors}.get(coop, trainer.learner.n_critics)
    assert n == expected_pairs
    last = rows[-1]
    assert np.isfinite(float(last["critic_loss"]))
    if algo != "nstep":  # N-Step's buffer lags one episode: its first actor update may come later
        assert sum(float(last[f"pick_train_{i}"]) for i in range(n)) == pytest.approx(1.0)
    assert np.isfinite(records[0]["final_return"])
