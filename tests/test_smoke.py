"""Every method x every coop variant trains a few hundred steps on Hopper-v5 and writes its run directory.

Actor and targets update on every iteration (``actor_delay=1``, ``target_period=1``): one compiled step per
configuration, the one that holds every part of the update (the critic-only step of a delayed schedule is
that step less its actor and target parts, run by the learner, resume and reference tests)."""

import csv
import os

import numpy as np
import pytest

from coopac import methods
from coopac.coop import BUILT_IN
from coopac.train import Trainer


@pytest.mark.parametrize("coop", BUILT_IN)
@pytest.mark.parametrize("algo", methods.ALGOS)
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
