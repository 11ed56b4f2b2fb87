"""How a run's method constants are resolved: the method's defaults (``Method.constants``, in its own module),
updated by the row of the environment family (``Method.per_env``; ``HalfCheetah-v5`` -> ``HalfCheetah``),
updated by the user's ``--method-arg NAME=VALUE``. An environment without a row uses the defaults, with a
warning for methods that have per-environment values. Sources are in spec section 2 (``docs/algorithms.md``).
``resolve_method`` is the one place a method is made what it runs as: its constants, then the layout they set.
"""

from __future__ import annotations

import math
import re
import warnings
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from coopac.methods.base import Method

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


def resolve(method: Method, env_id: str, overrides: dict | None = None) -> dict:
    """The constants of ``method`` on ``env_id``: its defaults, the env family's row, then ``overrides``
    (strings are parsed to the default's type). A value outside the method's ``choices`` or ``ranges`` is
    refused. Every error names the constant and the value (``ValueError``; the trainer makes it a user error)."""
    algo, choices, ranges = method.name, method.choices, method.ranges
    rows = {"default": dict(method.constants), **method.per_env}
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


def resolve_method(method: Method, env_id: str, overrides: dict | None = None) -> tuple[Method, dict]:
    """``(method as it runs, constants)`` on ``env_id``: the constants (``resolve``), then the layout they set
    (``Method.resolved``: MC's ``num_critics``, and the triplet combiner's need of 3); ``ValueError`` for
    either. What a ``Learner`` takes, and what a driver checks before any job starts."""
    consts = resolve(method, env_id, overrides)
    return method.resolved(consts), consts
