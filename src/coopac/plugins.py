"""Your own methods and environments in every command: modules imported before a command looks anything up.

A plugin is an ordinary Python module that calls ``coopac.methods.register(Method(...))`` and/or
``gymnasium.register(id=..., entry_point=...)`` when imported. Name it with ``--import MODULE`` (any
subcommand, repeatable); ``train`` records it in ``config.json`` (``imports``). What trains imports the
config's modules again (``--resume``, ``--config``, ``sweep``, ``reproduce``: the config is what you asked to
run); what only reads a run or a policy file (``eval``, ``export``, ``report``, ``coopac.load_policy``)
imports no module the file names, since importing runs the module's code: it asks for ``--import`` (in
Python, ``import MODULE`` first) where the module is not imported yet (``require``). Modules are looked up on
``sys.path`` and in the current directory. An installed package can instead declare an entry point in the
group ``coopac.plugins``; every such entry point is imported the first time a plugin is loaded.
"""

from __future__ import annotations

import importlib
import os
import sys

from coopac.errors import UserError

ENTRY_POINT_GROUP = "coopac.plugins"
_entry_points_loaded = False
_ENV_MODULES: dict[str, tuple[str, bool]] = {}  # env id -> (the module that registered it, did it replace one?)


def _env_specs() -> dict:
    import gymnasium as gym

    return {
        k: (repr(v.entry_point), v.max_episode_steps, repr(sorted(v.kwargs.items()))) for k, v in gym.registry.items()
    }


def env_origin(env_id: str) -> dict | None:
    """``{"module": ..., "replaced": bool}`` for an env id a plugin registered (``replaced``: the id existed
    before, a built-in or another module's, and the plugin changed it); None for one no plugin touched."""
    if env_id not in _ENV_MODULES:
        return None
    module, replaced = _ENV_MODULES[env_id]
    return {"module": module, "replaced": replaced}


def load(modules=()) -> None:
    """Import ``modules`` (names, e.g. ``mypkg.methods``) and the ``coopac.plugins`` entry points; an import
    that fails is one :class:`UserError` naming the module and why."""
    _load_entry_points()
    if modules and os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.append(os.getcwd())
    for name in modules:
        if not isinstance(name, str) or not name.strip():
            raise UserError(f"--import needs a module name, got {name!r}")
        before = _env_specs()
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            missing = f" (no module named {exc.name!r})" if exc.name and exc.name != name else ""
            raise UserError(f"--import {name}: module not found{missing}; is it installed or on PYTHONPATH?") from None
        except SystemExit as exc:  # a module that exits on import must not end coopac without a word
            raise UserError(f"--import {name}: importing it called sys.exit({exc.code!r})") from None
        except Exception as exc:  # noqa: BLE001 - the user's module: whatever it raised, say it in one line
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise UserError(f"--import {name}: importing it raised {type(exc).__name__}: {first}") from None
        for env_id, spec in _env_specs().items():  # what this module registered or changed
            if before.get(env_id) != spec:
                _ENV_MODULES[env_id] = (name, env_id in before)


def require(modules, env_id: object, source: str) -> None:
    """The plugin modules that a run's config.json or a policy file names (``modules``; and the module of
    ``env_id``'s ``module:Name-vN`` form, which gymnasium would import) already imported in this process
    (``--import``, the caller's own import, an entry point): coopac imports none itself for a file, so that
    reading a file runs no code; else one line naming them."""
    _load_entry_points()
    if not isinstance(modules, (list, tuple)) or not all(isinstance(m, str) and m.strip() for m in modules):
        raise UserError(f"{source} names its plugin modules as {modules!r}, not as a list of module names")
    if not isinstance(env_id, str):
        raise UserError(f"{source} names its env as {env_id!r}, not as an env id")
    wanted = [*modules, *([env_id.split(":", 1)[0]] if ":" in env_id else [])]
    missing = [m for m in dict.fromkeys(wanted) if m not in sys.modules]
    if missing:
        flags = " ".join(f"--import {m}" for m in missing)
        raise UserError(
            f"{source} was made with {flags}: coopac imports no module a file names (importing runs its code); "
            f"if you trust it, pass {flags} (in Python: import it first)"
        )


def settle(cfg):
    """``cfg`` validated, after what it needs from outside itself: the modules of ``cfg.imports`` (and the entry
    points) imported, the environment's ``COOPAC_SEED_THREADS`` and ``COOPAC_CPUS`` read (a bad value is one
    line here, before anything is written). The one loader before ``Config.validate``, which is pure."""
    from coopac.resources import job_cpus, seed_threads

    load(cfg.imports)
    seed_threads()
    job_cpus()
    return cfg.validate()


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001
            raise UserError(
                f"plugin entry point {ep.name!r} ({ep.value}) failed to load: {type(exc).__name__}: {exc}"
            ) from None


def add_flag(parser) -> None:
    parser.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=None,
        metavar="MODULE",
        help="import MODULE first: it registers your own methods or environments (repeatable; "
        "recorded in config.json by train)",
    )
