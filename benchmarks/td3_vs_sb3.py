"""Learning-phase steps/s of TD3 on HalfCheetah-v5: coopac (1 seed, 5 seeds) vs Stable-Baselines3 TD3 (PyTorch)
and SBX TD3 (Stable-Baselines-Jax, the JAX peer) with the same settings, run one after the other by this script.

    pip install -e '.[bench]'      # stable-baselines3, sbx-rl and the CPU torch wheel (torch==2.13.0)
    python benchmarks/td3_vs_sb3.py [--repeats 3] [--skip-sb3] [--skip-sbx]

Shared settings: 256-256 MLPs, Adam 1e-3, batch 256, buffer 1e6, gamma 0.99, tau 0.005, policy and target
delay 2, target noise 0.2 clipped 0.5, Gaussian exploration 0.1, one gradient step per env step, 1000
uniform warm-up steps. Measurement: inside each run, steps/s over consecutive windows of ``--window`` learning
steps (coopac: its own timing.csv, evaluation time excluded; SB3: a callback's clock); the first learning
window (compilation, first updates) is dropped; a run's figure is the median of its windows and the reported
figure the median over ``--repeats`` runs. The runs are interleaved: round r runs every variant once, coopac's
one-seed run, SB3's and SBX's back to back, so slow drift of a shared machine hits every side alike; the
coopac/SB3 and coopac/SBX ratios are given per round and as the median of the rounds' ratios. SB3 and SBX share
one driver (same arguments, same callback clock); SBX's TD3 takes the same constructor arguments.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial

from common import save, trained_sps

ENV = "HalfCheetah-v5"
WARMUP = 1000


def coopac_sps(seeds: list[int], learn: int, window: int, seed_batching: str = "auto") -> float:
    windows = trained_sps(
        "td3", warmup=WARMUP, learn=learn, window=window, env=ENV, seeds=seeds, seed_batching=seed_batching
    )
    return statistics.median(windows)


def sb3_sps(learn: int, window: int, library: str = "sb3") -> float:
    """SB3's TD3 (``library="sb3"``) or SBX's (``"sbx"``) on the shared settings."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.marks = {}

        def _on_step(self) -> bool:
            if self.num_timesteps >= WARMUP and (self.num_timesteps - WARMUP) % window == 0:
                self.marks[self.num_timesteps] = time.perf_counter()
            return True

    if library == "sbx":
        from sbx import TD3

        device = {}
    else:
        from stable_baselines3 import TD3

        device = {"device": "cpu"}
    env = gym.make(ENV)
    m = env.action_space.shape[0]
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=WARMUP,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        action_noise=NormalActionNoise(np.zeros(m), 0.1 * np.ones(m)),
        policy_kwargs={"net_arch": [256, 256]},
        seed=0,
        verbose=0,
        **device,
    )
    clock = Clock()
    model.learn(total_timesteps=WARMUP + learn, callback=clock)
    steps = sorted(clock.marks)
    rates = [(b - a) / (clock.marks[b] - clock.marks[a]) for a, b in zip(steps, steps[1:])]
    return statistics.median(rates[1:])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--learn", type=int, default=2400)
    parser.add_argument("--window", type=int, default=400)
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument("--skip-sbx", action="store_true")
    parser.add_argument("--one-seed-only", action="store_true", help="skip the 5-seed runs")
    args = parser.parse_args()
    res = {"env": ENV, "learn": args.learn, "window": args.window, "repeats": args.repeats}

    # coopac's one-seed run and SB3's run back to back in each round, then the 5-seed runs
    variants = {"coopac_1seed": lambda: coopac_sps([0], args.learn, args.window)}
    if not args.skip_sb3:
        import torch

        res["torch_threads"] = torch.get_num_threads()
        variants["sb3_1seed"] = lambda: sb3_sps(args.learn, args.window)
    if not args.skip_sbx:
        variants["sbx_1seed"] = lambda: sb3_sps(args.learn, args.window, "sbx")
    if not args.one_seed_only:
        for batching in ("loop", "vmap"):
            variants[f"coopac_5seeds_{batching}_per_seed"] = partial(
                coopac_sps, [0, 1, 2, 3, 4], args.learn // 3, args.window // 2, batching
            )
    runs = {name: [] for name in variants}
    for r in range(args.repeats):
        for name, fn in variants.items():
            runs[name].append(fn())
            print(f"round {r + 1}: {name} {runs[name][-1]:.1f} steps/s", flush=True)
    for name, xs in runs.items():
        res[name] = {"median": statistics.median(xs), "runs": xs}
        print(f"{name}: {res[name]['median']:.1f} steps/s (runs {', '.join(f'{x:.1f}' for x in xs)})", flush=True)
    for peer, label, key in (("sb3_1seed", "SB3", "ratio_1seed"), ("sbx_1seed", "SBX", "ratio_sbx_1seed")):
        if peer in runs:
            ratios = [c / s for c, s in zip(runs["coopac_1seed"], runs[peer])]
            res[f"{key}_per_round"] = ratios
            res[key] = statistics.median(ratios)
            print(
                f"coopac / {label}, one seed: {res[key]:.2f}x (median of rounds: "
                f"{', '.join(f'{x:.2f}' for x in ratios)})"
            )
    print("saved", save("td3_vs_sb3", res))


if __name__ == "__main__":
    main()
