"""Registry of the base methods (``--algo``). One module per paper; see each module's docstring."""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from coopac.methods.base import Ctx, Method, min_over_critics_target  # noqa: F401

ALGOS = ("td3", "cal", "darc", "sd3", "gd3", "sw", "mc", "nstep", "osq", "pc")
_REGISTRY: dict[str, Method] = {}


_MODULES: dict[str, str] = {}  # the module that registered each user-defined method
_FILES: dict[str, str | None] = {}  # and its file: the same file registering again is the same definition


def register(method: Method, replace: bool = False) -> Method:
    """Add a user-defined method; afterwards ``--algo NAME`` and every ``--coop`` variant work with it. A name
    that is taken (a built-in such as ``td3``, or another plugin's) is refused unless ``replace=True``; the
    same file registering it again (a script that its own run imports as a module) is the same definition.
    The registering module is recorded with every run of the method (``module_of``)."""
    from coopac.rundir import check_name

    check_name(method.name, "method")
    caller = sys._getframe(1).f_globals
    again = _FILES.get(method.name) is not None and _FILES.get(method.name) == caller.get("__file__")
    if not replace and not again and (method.name in ALGOS or method.name in _REGISTRY):
        raise ValueError(
            f"a method named {method.name!r} is already registered ({module_of(method.name) or 'built in'}); "
            "choose another name, or pass replace=True to replace it (its runs then record your module)"
        )
    name = caller.get("__name__", "?")
    if not (again and name == "__main__"):  # a script that its own run imports again: its module's name
        _MODULES[method.name] = name
    _FILES[method.name] = caller.get("__file__")
    _REGISTRY[method.name] = method
    return method


def module_of(name: str) -> str | None:
    """The module that registered ``name``, None for a built-in method."""
    return _MODULES.get(name)


def available() -> list[str]:
    names = [a for a in ALGOS if _load(a) is not None]
    return names + sorted(n for n in _REGISTRY if n not in names)


def _load(name: str) -> Method | None:
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name not in ALGOS:
        return None
    method = importlib.import_module(f"coopac.methods.{name}").METHOD
    _REGISTRY[name] = method
    return method


def get(name: str) -> Method:
    method = _load(name)
    if method is None:
        raise KeyError(name)
    return method


def __getattr__(name: str):  # the names and the registry without JAX; Method and its kin load it when asked for
    if name in ("Ctx", "Method", "min_over_critics_target"):
        from coopac.methods import base

        return getattr(base, name)
    raise AttributeError(f"module 'coopac.methods' has no attribute {name!r}")
