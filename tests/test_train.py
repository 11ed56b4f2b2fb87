"""End-to-end training: determinism, seed independence, truncation, learning to a threshold."""

import filecmp
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ConstantRewardEnv, small_flags

from coopac import nets
from coopac.train import Trainer


def run(cfg, **kw):
    trainer = Trainer(cfg, progress=False, tensorboard=kw.pop("tensorboard", False), **kw)
    records = trainer.run()
    return trainer, records


def test_run_directory_contract(make_config):
    cfg = make_config(steps=400, warmup=200, eval_every=200)
    trainer, records = run(cfg, tensorboard=True)
    d = trainer.dirs[0]
    assert d.endswith(os.path.join("Pendulum-v1", "td3", "seed0"))
    for name in ("config.json", "metrics.csv", "timing.csv", "done.json", "tb", "checkpoint"):
        assert os.path.exists(os.path.join(d, name)), name
    config = json.load(open(os.path.join(d, "config.json")))
    assert config["seed"] == 0 and config["config"]["algo"] == "td3" and "jax" in config["versions"]
    done = json.load(open(os.path.join(d, "done.json")))
    assert done["final_return"] == records[0]["final_return"]
    lines = open(os.path.join(d, "metrics.csv")).read().splitlines()
    assert lines[0].startswith("step,return_mean,return_std") and len(lines) == 3
    assert [line.split(",")[0] for line in lines[1:]] == ["200", "400"]


def test_same_seed_same_metrics(make_config, tmp_path):
    a, _ = run(make_config(out=str(tmp_path / "a")))
    b, _ = run(make_config(out=str(tmp_path / "b")))
    assert filecmp.cmp(os.path.join(a.dirs[0], "metrics.csv"), os.path.join(b.dirs[0], "metrics.csv"), shallow=False)
    c, _ = run(make_config(out=str(tmp_path / "c"), seeds=[1]))
    assert open(os.path.join(a.dirs[0], "metrics.csv")).read() != open(os.path.join(c.dirs[0], "metrics.csv")).read()


def assert_same_seed(a, k, b, j):
    """Seed k of trainer a and seed j of trainer b: byte-identical metrics.csv, bit-identical state."""
    assert filecmp.cmp(os.path.join(a.dirs[k], "metrics.csv"), os.path.join(b.dirs[j], "metrics.csv"), shallow=False)
    for x, y in zip(jax.tree.leaves(a.seeds.trees(a.states)[k]), jax.tree.leaves(b.seeds.trees(b.states)[j])):
        assert np.array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("algo,coop", [("td3", "none"), ("darc", "II")])
def test_seeds_together_equal_seeds_alone(make_config, tmp_path, algo, coop):
    together, _ = run(make_config(algo=algo, coop=coop, seeds=[0, 1], out=str(tmp_path / "together")))
    for k, seed in enumerate([0, 1]):
        alone, _ = run(make_config(algo=algo, coop=coop, seeds=[seed], out=str(tmp_path / f"alone{seed}")))
        assert_same_seed(together, k, alone, 0)


@pytest.mark.parametrize("algo,coop", [("td3", "none"), ("darc", "II")])
def test_threaded_seeds_equal_the_loop_bit_for_bit(make_config, tmp_path, algo, coop):
    """--seed-batching threads runs loop's per-seed program from several threads at once: same numbers."""
    loop, _ = run(make_config(algo=algo, coop=coop, seeds=[0, 1, 2], out=str(tmp_path / "loop"), seed_batching="loop"))
    threads, _ = run(
        make_config(algo=algo, coop=coop, seeds=[0, 1, 2], out=str(tmp_path / "threads"), seed_batching="threads")
    )
    assert not hasattr(loop.seeds, "_pool") and threads.seeds._pool is not None  # the pool did the stepping
    for k in range(3):
        assert_same_seed(loop, k, threads, k)


def _start_q(trainer):
    obs = jnp.array([[0.5, -0.5]])
    st = trainer.seeds.trees(trainer.states)[0]
    a = nets.actor_apply(nets.index(st.actor, 0), obs)
    return float(nets.critic_apply(nets.index(st.critic, 0), obs, a)[0])


def test_truncation_bootstraps_termination_does_not(make_config):
    """Reward 1 forever, time limit 20, gamma 0.9: bootstrapping through truncation gives Q = 1/(1-0.9) = 10.
    Treating truncation as termination would give 1 / (1 - 0.9 * 19/20) ~ 6.9 on this unobserved clock."""
    cfg = make_config(
        env="coopac-test/ConstantReward-v0",
        gamma=0.9,
        steps=2500,
        warmup=200,
        eval_every=2500,
        eval_episodes=1,
        checkpoint_every=0,
        tau=0.1,
        target_period=1,
    )
    trainer, records = run(cfg)
    assert float(np.asarray(trainer.buffers[0].data["terminated"][: len(trainer.buffers[0])]).max()) == 0.0
    assert _start_q(trainer) == pytest.approx(10.0, rel=0.05)
    assert records[0]["last_return"] == 20.0


def test_termination_is_not_bootstrapped(make_config):
    """Terminate after 1 step with reward 1 (Pendulum with a terminating wrapper): Q = r = 1 exactly."""
    import gymnasium as gym

    class Terminating(ConstantRewardEnv):
        def step(self, action):
            return np.array([0.5, -0.5], np.float32), 1.0, True, False, {}

    if "coopac-test/Terminating-v0" not in gym.envs.registry:
        gym.register("coopac-test/Terminating-v0", entry_point=Terminating, max_episode_steps=20)
    cfg = make_config(
        env="coopac-test/Terminating-v0",
        gamma=0.9,
        steps=1500,
        warmup=200,
        eval_every=1500,
        eval_episodes=1,
        checkpoint_every=0,
        tau=0.1,
        target_period=1,
    )
    trainer, _ = run(cfg)
    assert _start_q(trainer) == pytest.approx(1.0, abs=0.05)


# Learning to a threshold: 64-64 networks are enough for Pendulum in 15k steps (seeds 0-3 end between -133 and
# -181, alone and with either coop variant; the threshold is -250) and cost far less than the paper's 256-256.
LEARN = dict(
    steps=15_000,
    warmup=1000,
    eval_every=1000,
    eval_episodes=5,
    batch_size=256,
    hidden=[64, 64],
    value_hidden=[64, 64],
    buffer_size=1_000_000,
    checkpoint_every=0,
)


@pytest.mark.slow
def test_td3_learns_pendulum(make_config):
    _, records = run(make_config(**LEARN))
    assert records[0]["final_return"] >= -250, records


@pytest.mark.slow
@pytest.mark.parametrize("coop", ["I", "II"])
def test_td3_two_pairs_with_coop_learns_pendulum(make_config, coop):
    trainer, records = run(make_config(coop=coop, pairs=2, **LEARN))
    assert records[0]["final_return"] >= -250, records
    rows = open(os.path.join(trainer.dirs[0], "metrics.csv")).read().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    picks = float(last["pick_train_0"]) + float(last["pick_train_1"])
    assert picks == pytest.approx(1.0) and float(last["coop_loss"]) >= 0


def test_track_wandb_offline_smoke(tmp_path, monkeypatch):
    """--track wandb logs the evaluation scalars and the config to an offline W&B run in the seed directory."""
    pytest.importorskip("wandb", reason="wandb is part of the test extras")
    from coopac.cli import main

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    out = tmp_path / "runs"
    assert (
        main(
            [
                "train",
                "--env",
                "Pendulum-v1",
                *small_flags(False, steps=400, eval_episodes=1, buffer_size=None),  # test_cli's run: its programs
                "--no-progress",  # TensorBoard stays on: it is written beside W&B
                "--track",
                "wandb",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    seed_dir = out / "Pendulum-v1" / "td3" / "seed0"
    runs = list((seed_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and list(runs[0].glob("*.wandb"))
    assert (seed_dir / "tb").exists()  # TensorBoard still written beside it
