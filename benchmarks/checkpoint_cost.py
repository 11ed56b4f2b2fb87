"""Disk cost and time of a checkpoint of a TD3 HalfCheetah-v5 run holding 1M transitions.

The buffer is filled with 1M synthetic transitions (the replay arrays are memory-mapped files in the run
directory), then ``save_checkpoint`` is timed three times: the first flushes the whole buffer to disk, the
later ones only what changed since (here: 10k new transitions, as between two evaluations).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np
from common import save

from coopac.config import Config
from coopac.train import Trainer


def du(path: str) -> int:
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            total += os.stat(os.path.join(dirpath, f)).st_blocks * 512
    return total


def main():
    with tempfile.TemporaryDirectory(dir=os.getcwd()) as out:
        cfg = Config(algo="td3", env="HalfCheetah-v5", steps=1_000_000, out=out)
        trainer = Trainer(cfg, progress=False, tensorboard=False)
        trainer._setup()
        buf = trainer.buffers[0]
        rng = np.random.default_rng(0)
        chunk = 100_000
        for start in range(0, 1_000_000, chunk):
            for arr in buf.data.values():
                arr[start : start + chunk] = rng.normal(size=arr[start : start + chunk].shape).astype(np.float32)
        buf.size, buf.pos = 1_000_000, 0
        times = []
        for k in range(3):
            if k:
                for arr in buf.data.values():
                    arr[k * 10_000 : (k + 1) * 10_000] += 1.0
            trainer.t = 10_000 * (k + 1)
            start = time.perf_counter()
            trainer.save_checkpoint()
            times.append(time.perf_counter() - start)
        d = trainer.dirs[0]
        res = {
            "seconds_first_full_flush": times[0],
            "seconds_incremental": times[1:],
            "replay_bytes": du(os.path.join(d, "replay")),
            "checkpoint_dir_bytes": du(os.path.join(d, "checkpoint")),
            "one_step_dir_bytes": du(os.path.join(d, "checkpoint", f"step-{trainer.t}")),
        }
        trainer._close()
    print(res)
    print("saved", save("checkpoint_cost", res))


if __name__ == "__main__":
    main()
