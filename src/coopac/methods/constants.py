"""Every method constant in one table, with per-environment values where the papers give them.

``resolve(algo, env_id, overrides)`` returns the constants for one run: the method's defaults, updated by
the row of the environment family (``HalfCheetah-v5`` -> ``HalfCheetah``), updated by the user's
``--method-arg NAME=VALUE``. An environment without a row uses the defaults, with a warning for methods that
have per-environment values. Sources are in spec section 2 (``docs/algorithms.md``).
"""

from __future__ import annotations

import math
import re
import warnings

# method -> {"default": {...}, "<EnvFamily>": {...}}
TABLE: dict[str, dict[str, dict]] = {
    "td3": {"default": {}},
    "cal": {"default": {"beta": 0.019, "pure_al": False}},
    "darc": {
        "default": {"lambda": 0.1, "nu": 0.005},
        "HalfCheetah": {"lambda": 0.1},
        "Hopper": {"lambda": 0.15},
        "Walker2d": {"lambda": 0.1},
        "Ant": {"lambda": 0.25},
        "BipedalWalker": {"lambda": 0.4},
        "Humanoid": {"lambda": 0.05},
    },
    "sd3": {
        "default": {"beta": 0.001, "samples": 50, "importance_sampling": False},
        "Ant": {"beta": 0.001},
        "HalfCheetah": {"beta": 0.005},
        "Hopper": {"beta": 0.05},
        "Walker2d": {"beta": 0.1},
        "Humanoid": {"beta": 0.05},
        "BipedalWalker": {"beta": 0.05},
        "LunarLanderContinuous": {"beta": 0.5},
        "Swimmer": {"beta": 500.0},
    },
    "gd3": {
        "default": {
            "activation": "poly",
            "beta": 2.0,
            "alpha": 0.05,
            "bias": 0.0,
            "root": 2.718281828459045,
            "samples": 50,
        }
    },
    "sw": {"default": {"beta_high": 0.5, "alpha": 0.05, "num_critics": 2}},
    "mc": {"default": {"num_critics": 3, "combiner": "min", "triplet_beta": 0.5}},
    "nstep": {
        "default": {"n": 100, "alpha": 0.001, "lambda": 0.9},
        "HalfCheetah": {"n": 300, "alpha": 0.01, "lambda": 0.9},
        "Hopper": {"n": 100, "alpha": 0.0005, "lambda": 0.9},
        "Walker2d": {"n": 150, "alpha": 0.001, "lambda": 0.9},
        "Ant": {"n": 100, "alpha": 0.005, "lambda": 0.1},
        "Swimmer": {"n": 100, "alpha": 0.005, "lambda": 0.8},
        "LunarLanderContinuous": {"n": 20, "alpha": 0.005, "lambda": 0.4},
    },
    "osq": {"default": {"normalize": False, "ref_variance": 0.1}},
    "pc": {"default": {"softmax_target": True, "discrepancy_weight": True, "beta": 0.001, "samples": 50}},
}
# PC's relaxed softmax borrows SD3's per-env beta (spec 2.10).
for _family, _row in TABLE["sd3"].items():
    if _family != "default":
        TABLE["pc"][_family] = {"beta": _row["beta"]}

FAMILY = re.compile(r"^(?:[\w.]+/)?(?P<family>[A-Za-z0-9]+?)(?:-v\d+)?$")


def env_family(env_id: str) -> str:
    """``HalfCheetah-v5`` -> ``HalfCheetah``; ``gymnasium_robotics/Foo-v1`` -> ``Foo``."""
    match = FAMILY.match(env_id)
    return match.group("family") if match else env_id


def parse_value(text: str, like):
    """Parse a --method-arg value to the type of the default it replaces."""
    if isinstance(like, bool):
        lowered = text.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected true or false, got {text!r}")
    if isinstance(like, int):
        return int(text)
    if isinstance(like, float):
        return float(text)
    return text


def _check_range(algo: str, name: str, value, bounds) -> None:
    low, high = bounds
    if (low is not None and value < low) or (high is not None and value > high):
        where = (
            f"in [{low}, {high}]"
            if low is not None and high is not None
            else (f">= {low}" if low is not None else f"<= {high}")
        )
        raise ValueError(f"--method-arg {name}={value}: {algo}'s {name} must be {where}")


def resolve(
    algo: str,
    env_id: str,
    overrides: dict | None = None,
    choices: dict | None = None,
    defaults: dict | None = None,
    ranges: dict | None = None,
) -> dict:
    """The constants of ``algo`` on ``env_id``: the defaults, the env's row, then ``overrides`` (strings are
    parsed to the default's type). ``choices`` (constant -> allowed values) rejects a value outside them;
    ``defaults`` are a registered method's own constants (``Method.constants``), for an algo this table
    lacks; ``ranges`` (constant -> inclusive (low, high)) rejects a value outside them. Every error names
    the constant and the value (``ValueError``; the trainer makes it a user error)."""
    rows = TABLE.get(algo, {"default": dict(defaults or {})})
    consts = dict(rows["default"])
    family = env_family(env_id)
    if family in rows:
        consts.update(rows[family])
    for name, value in (overrides or {}).items():
        if name not in consts:
            known = ", ".join(sorted(consts)) or "none"
            raise ValueError(f"--method-arg {name}: {algo} has no constant {name!r} (known: {known})")
        like = consts[name]
        try:
            consts[name] = parse_value(value, like) if isinstance(value, str) else value
        except ValueError:
            kind = "true or false" if isinstance(like, bool) else type(like).__name__
            raise ValueError(
                f"--method-arg {name}={value}: {algo}'s {name} is {kind} (default {like!r}), got {value!r}"
            ) from None
        if isinstance(consts[name], float) and not math.isfinite(consts[name]):
            raise ValueError(f"--method-arg {name}={value}: must be finite")
    for name, bounds in (ranges or {}).items():
        if name in consts:
            _check_range(algo, name, consts[name], bounds)
    for name, allowed in (choices or {}).items():
        if consts.get(name) not in allowed:
            raise ValueError(
                f"--method-arg {name}={consts.get(name)}: {algo}'s {name} must be one of {', '.join(map(str, allowed))}"
            )
    if family not in rows and len(rows) > 1:
        overridden = sorted(overrides or {})
        text = f"; --method-arg sets {', '.join(overridden)}" if overridden else ""
        warnings.warn(
            f"{algo}: no per-environment constants for {env_id!r}; using the defaults{text}: {consts}", stacklevel=2
        )
    return consts
