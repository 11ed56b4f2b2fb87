"""``--preset``: named sets of config values, for the fields a command line or config file does not give.

* ``paper`` (the default): the seed paper's protocol for every method (spec 1.3): 256-256 networks, Adam
  1e-3, batch 256, 10k uniform warm-up, 10 evaluation episodes every 10k steps, 1M steps. It is
  :class:`coopac.config.Config`'s own defaults, so it changes nothing.
* ``native``: each baseline's own authors' settings where their official code gives them (spec 1.3's
  "native" column and section 2): networks, learning rates, batch, discount, warm-up, target period and
  evaluation period. MC and PC are reconstructions without official code, so ``native`` is ``paper`` for them.
* ``quick``: a small budget for trying things: 20k steps unless ``--steps`` says otherwise, the warm-up and the
  evaluation period scaled to the budget (a tenth, a twentieth), 5 evaluation episodes.

An explicit flag (or ``--config`` key) always wins over the preset; ``config.json`` records the preset and
every resolved value.
"""

from __future__ import annotations

import dataclasses

from coopac.errors import UserError

PRESETS = ("paper", "native", "quick")

_TD3_FAMILY = {
    "hidden": [256, 256],
    "lr_actor": 3e-4,
    "lr_critic": 3e-4,
    "batch_size": 256,
    "warmup": 25_000,
    "target_period": 2,
}
_DARC_FAMILY = {
    "hidden": [400, 300],
    "lr_actor": 1e-3,
    "lr_critic": 1e-3,
    "batch_size": 100,
    "warmup": 10_000,
    "eval_every": 5_000,
    "target_period": 1,
}
NATIVE = {
    "td3": {**_TD3_FAMILY, "eval_every": 5_000},
    "cal": {**_TD3_FAMILY, "gamma": 0.98, "target_period": 1},
    "darc": _DARC_FAMILY,
    "sd3": _DARC_FAMILY,
    "gd3": _DARC_FAMILY,
    "sw": {**_TD3_FAMILY, "eval_every": 1_000},
    "osq": {**_TD3_FAMILY, "eval_every": 1_000},  # start steps: 25k in the help text (the script uses 1000)
    "nstep": {
        "hidden": [256, 256],
        "lr_actor": 1e-3,
        "lr_critic": 1e-3,
        "batch_size": 256,
        "warmup": 10_000,
        "eval_every": 5_000,
        "target_period": 2,
    },
    "mc": {},  # reconstructions: no official code, so no native values
    "pc": {},
}
QUICK_STEPS = 20_000


def values(preset: str, algo: str, steps: int | None) -> dict:
    """The config values ``preset`` sets for ``algo``; ``steps`` is the budget when given explicitly."""
    if preset not in PRESETS:
        raise UserError(f"unknown --preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if preset == "paper":
        return {}
    if preset == "native":
        return dict(NATIVE.get(algo, {}))
    steps = QUICK_STEPS if steps is None else steps
    return {
        "steps": steps,
        "warmup": min(10_000, max(1, steps // 10)),
        "eval_every": max(1, steps // 20),
        "eval_episodes": 5,
    }


def apply(cfg, explicit: set):
    """``cfg`` with its preset's values on every field not in ``explicit`` (the fields the user gave)."""
    steps = cfg.steps if "steps" in explicit else None
    chosen = {k: v for k, v in values(cfg.preset, cfg.algo, steps).items() if k not in explicit}
    return dataclasses.replace(cfg, **chosen)
