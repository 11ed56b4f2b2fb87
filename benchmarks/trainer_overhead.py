"""What the trainer adds to the compiled step: a TD3 HalfCheetah-v5 run with timers around its parts, then the
same compiled call back to back in the same process.

    python benchmarks/trainer_overhead.py [--learn 3000]

Timed inside the run (learning phase only, medians per environment step): the env step (Gymnasium's wrappers
included), ``ReplayBuffer.add``, ``ReplayBuffer.sample``, the seed runner's ``step`` (the fused update-and-act
call until the action is on the host) and the trainer's whole ``_learn_and_act``. The run's own steps/s
(``timing.csv``) gives the time per environment step; what it spends beyond the call is the trainer's
overhead. Right after the run, ``--calls`` back-to-back calls of the same executable on the run's final state
and one of its minibatches show whether the call is slower between env steps than without them.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import os
import statistics
import tempfile
import time

from common import save, time_steps

ENV = "HalfCheetah-v5"
WARMUP = 1000


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--learn", type=int, default=3000)
    parser.add_argument("--window", type=int, default=400)
    parser.add_argument("--calls", type=int, default=600, help="back-to-back calls after the run (0: none)")
    parser.add_argument("--algo", default="td3")
    parser.add_argument("--coop", default="none")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON line instead of saving")
    args = parser.parse_args()

    import numpy as np

    from coopac.buffer import ReplayBuffer
    from coopac.config import Config
    from coopac.train import Trainer

    times = collections.defaultdict(list)
    learning = [False]

    def timed(fn, key):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            if learning[0]:
                times[key].append(time.perf_counter() - t0)
            return out

        return wrapper

    with tempfile.TemporaryDirectory() as out:
        cfg = Config(
            env=ENV,
            algo=args.algo,
            coop=args.coop,
            seeds=[args.seed],
            steps=WARMUP + args.learn,
            warmup=WARMUP,
            eval_every=args.window,
            eval_episodes=1,
            checkpoint_every=0,
            out=out,
        )
        trainer = Trainer(cfg, progress=False, tensorboard=False)
        learner = trainer.learner
        trainer.seeds.step = timed(trainer.seeds.step, "step_seeds")
        for name in ("add", "sample"):
            setattr(ReplayBuffer, name, timed(getattr(ReplayBuffer, name), name))
        learn_and_act = timed(trainer._learn_and_act, "learn_and_act")

        def learn_and_act_timed(t):
            learning[0] = t > WARMUP + args.window  # drop the warm-up and the compiling first window
            learn_and_act(t)

        trainer._learn_and_act = learn_and_act_timed
        setup = trainer._setup

        def setup_timed():
            setup()
            for env in trainer.collector.envs:
                env.step = timed(env.step, "env_step")

        trainer._setup = setup_timed
        trainer.run()
        learning[0] = False
        rows = list(csv.DictReader(open(os.path.join(trainer.dirs[0], "timing.csv"))))
        learning_rows = [r for r in rows if int(r["step"]) > WARMUP + args.window]
        sps = statistics.median(float(r["sps"]) for r in learning_rows)
        eval_ms = 1e3 * statistics.median(float(r["eval_seconds"]) for r in learning_rows) / args.window

        batch = trainer.buffers[0].sample(np.random.default_rng(1), learner.n_batches, cfg.batch_size)
        state = trainer.seeds.trees(trainer.states)[0]
        back_to_back = []
        if args.calls:
            _, _, back_to_back = time_steps(
                trainer.seeds, state, batch, trainer.collector.obs[0].copy(), trainer.iteration + 1, args.calls
            )

    res = {"algo": args.algo, "coop": args.coop, "learn": args.learn, "window": args.window, "steps_per_s": sps}
    res["ms_per_env_step"] = 1e3 / sps
    res["eval_ms_per_env_step"] = eval_ms  # evaluation time of a window, spread over its steps
    for key, xs in times.items():  # medians, and means (a step's parts add up in means, not in medians)
        res[f"{key}_ms_median"] = 1e3 * statistics.median(xs)
        res[f"{key}_ms_mean"] = 1e3 * statistics.fmean(xs)
    if back_to_back:
        res["step_seeds_back_to_back_ms_median"] = 1e3 * statistics.median(back_to_back[50:])
    res["overhead_ms"] = res["ms_per_env_step"] - res["step_seeds_ms_median"]
    if args.json:
        print(json.dumps(res))
        return
    for key, value in res.items():
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    print("saved", save("trainer_overhead", res))


if __name__ == "__main__":
    main()
