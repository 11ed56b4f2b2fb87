"""Learning-phase steps/s of TD3 on HalfCheetah-v5: coopac (1 seed and 5 seeds) vs Stable-Baselines3 TD3
with the same settings, in this one script, on this machine.

    pip install -e '.[bench]'      # stable-baselines3 and the CPU torch wheel (torch==2.13.0)
    python benchmarks/td3_vs_sb3.py [--repeats 3] [--n1 500] [--n2 2500]

Settings shared by both: 256-256 MLPs, Adam 1e-3, batch 256, buffer 1e6, gamma 0.99, tau 0.005, policy and
target delay 2, target noise 0.2 clipped 0.5, Gaussian exploration 0.1, one gradient step per env step.
See benchmarks/common.py for how steps/s is measured (differential, median of repeats).
"""
from __future__ import annotations

import argparse
import time

from common import coopac_run_seconds, differential_sps, save

ENV = "HalfCheetah-v5"


def sb3_run_seconds(warmup: int, learn: int) -> float:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make(ENV)
    m = env.action_space.shape[0]
    model = TD3("MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=warmup, batch_size=256,
                tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=0.2,
                target_noise_clip=0.5, action_noise=NormalActionNoise(np.zeros(m), 0.1 * np.ones(m)),
                policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=warmup + learn)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--n1", type=int, default=500)
    parser.add_argument("--n2", type=int, default=2500)
    parser.add_argument("--skip-sb3", action="store_true")
    args = parser.parse_args()
    results = {"env": ENV, "n1": args.n1, "n2": args.n2, "warmup": args.warmup, "repeats": args.repeats}
    results["coopac_1seed"] = differential_sps(
        lambda n: coopac_run_seconds(ENV, "td3", "none", [0], args.warmup, n), args.n1, args.n2, args.repeats)
    print("coopac TD3, 1 seed:", results["coopac_1seed"], flush=True)
    five = lambda n: coopac_run_seconds(ENV, "td3", "none", [0, 1, 2, 3, 4], args.warmup, n)  # noqa: E731
    results["coopac_5seeds"] = differential_sps(five, args.n1 // 2, args.n2 // 2, args.repeats)
    results["coopac_5seeds"]["env_steps_per_s_all_seeds"] = 5 * results["coopac_5seeds"]["median"]
    print("coopac TD3, 5 seeds (per seed):", results["coopac_5seeds"], flush=True)
    five_v = lambda n: coopac_run_seconds(ENV, "td3", "none", [0, 1, 2, 3, 4], args.warmup, n, seed_batching="vmap")  # noqa: E731
    results["coopac_5seeds_vmap"] = differential_sps(five_v, args.n1 // 2, args.n2 // 2, args.repeats)
    print("coopac TD3, 5 seeds vmap (per seed):", results["coopac_5seeds_vmap"], flush=True)
    if not args.skip_sb3:
        import torch

        results["torch_threads"] = torch.get_num_threads()
        results["sb3"] = differential_sps(lambda n: sb3_run_seconds(args.warmup, n), args.n1, args.n2, args.repeats)
        print("SB3 TD3:", results["sb3"], flush=True)
        results["ratio_1seed_vs_sb3"] = results["coopac_1seed"]["median"] / results["sb3"]["median"]
        print(f"coopac / SB3 (1 seed): {results['ratio_1seed_vs_sb3']:.2f}x")
    print("saved", save("td3_vs_sb3", results))


if __name__ == "__main__":
    main()
