"""Registry of the base methods (``--algo``). One module per paper; see each module's docstring."""

from __future__ import annotations

import importlib

from coopac.methods.base import Ctx, Method, min_over_critics_target  # noqa: F401

ALGOS = ("td3", "cal", "darc", "sd3", "gd3", "sw", "mc", "nstep", "osq", "pc")
_REGISTRY: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add a user-defined method; afterwards ``--algo NAME`` and every ``--coop`` variant work with it."""
    _REGISTRY[method.name] = method
    return method


def available() -> list[str]:
    names = [a for a in ALGOS if _load(a) is not None]
    return names + sorted(n for n in _REGISTRY if n not in names)


def _load(name: str) -> Method | None:
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name not in ALGOS:
        return None
    return register(importlib.import_module(f"coopac.methods.{name}").METHOD)


def get(name: str) -> Method:
    method = _load(name)
    if method is None:
        raise KeyError(name)
    return method
