"""Bit-identity of the compiled update across a code change: every state leaf and every action after a few
fused steps, for the configurations a refactor of the learner must keep.

    python benchmarks/snapshot.py save before.npz      # on the old code
    python benchmarks/snapshot.py save after.npz       # on the new code
    python benchmarks/snapshot.py compare before.npz after.npz

HalfCheetah-v5 sizes (obs 17, act 6), batch 256, random replay rows and observations from a fixed seed,
40 iterations each (actor and target steps on their schedule). Compare only files made on one machine.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import runner  # noqa: E402

CONFIGS = {  # name -> (algo, coop, Config fields)
    "td3-I": ("td3", "I", {}),
    "td3-II": ("td3", "II", {}),
    "td3-II-p3": ("td3", "II", {"pairs": 3}),
    "td3-actor": ("td3", "actor", {}),
    "td3-critic": ("td3", "critic", {}),
    "mc-I": ("mc", "I", {}),
    "darc-II-train": ("darc", "II", {"value_net": "train"}),
    "cal-I": ("cal", "I", {}),
    "cal-II-train": ("cal", "II", {"value_net": "train"}),
    "sd3-II": ("sd3", "II", {}),
    "nstep-I": ("nstep", "I", {}),
    "osq-II": ("osq", "II", {}),
    "sw-II": ("sw", "II", {}),
    "gd3-I": ("gd3", "I", {}),
    "td3-none": ("td3", "none", {}),
    "darc-none": ("darc", "none", {}),
}
ITERATIONS = 40


def leaf_name(keystr: str) -> str:
    """A state leaf's name whatever holds the state: ``[0]['actor']['w0']`` (a dict) and ``[0].actor['w0']``
    (a NamedTuple) are both ``[0]actor['w0']``."""
    return re.sub(
        r"^(\[\d+\])?(?:\['(\w+)'\]|\.(\w+))", lambda m: (m.group(1) or "") + (m.group(2) or m.group(3)), keystr
    )


def snapshot(name: str) -> dict[str, np.ndarray]:
    algo, coop, fields = CONFIGS[name]
    seeds = runner(algo, coop, seed_batching="loop", **fields)
    lrn = seeds.learner
    states = seeds.init([0])
    rng = np.random.default_rng(0)
    from coopac.buffer import Layout

    width = Layout(17, 6).width
    out = {}
    for it in range(1, ITERATIONS + 1):
        rows = rng.normal(size=(1, lrn.n_batches, 256, width)).astype(np.float32)
        obs = rng.normal(size=(1, 17)).astype(np.float32)
        states, action, pick = seeds.step(states, rows, obs, it)
        out[f"{name}/action/{it}"] = np.asarray(action)
        out[f"{name}/pick/{it}"] = np.asarray(pick)
    for path, leaf in jax.tree_util.tree_flatten_with_path(jax.device_get(seeds.trees(states)))[0]:
        out[f"{name}/state/{leaf_name(jax.tree_util.keystr(path))}"] = np.asarray(leaf)
    return out


def named(arrays) -> dict[str, np.ndarray]:
    """A saved snapshot with its state leaves under ``leaf_name`` (files saved before it used raw key paths)
    and the current checkpoint format's names (``checkpoint.rename_3``: V and V_N under ``aux``)."""
    from coopac.checkpoint import rename_3

    out = {}
    for key in arrays.files:
        name, kind, rest = key.split("/", 2) if key.count("/") >= 2 else (key, "", "")
        if kind != "state":
            out[key] = arrays[key]
            continue
        index, body = re.match(r"^(\[\d+\])?(.*)$", leaf_name(rest)).groups()
        out[f"{name}/state/{leaf_name((index or '') + rename_3('.' + body))}"] = arrays[key]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save")
    s.add_argument("path")
    s.add_argument("--configs", default=",".join(CONFIGS))
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    if args.cmd == "save":
        arrays = {}
        for name in args.configs.split(","):
            arrays.update(snapshot(name))
            print(f"{name}: {sum(k.startswith(name + '/') for k in arrays)} arrays", flush=True)
        np.savez(args.path, **arrays)
        return 0
    a, b = named(np.load(args.a)), named(np.load(args.b))
    names = sorted({k.split("/")[0] for k in a})
    bad = 0
    for name in names:
        keys = [k for k in a if k.startswith(name + "/")]
        differ = [k for k in keys if k not in b or not np.array_equal(a[k], b[k], equal_nan=True)]
        bad += bool(differ)
        print(
            f"{name}: {len(keys)} arrays, " + ("bit-identical" if not differ else f"{len(differ)} DIFFER: {differ[:3]}")
        )
    print(f"{len(names) - bad} of {len(names)} configurations bit-identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
