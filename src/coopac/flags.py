"""Flags from the configuration: one home for turning :class:`coopac.config.Config` fields into argparse flags
and back, and for the value parsers they use, shared by ``coopac train`` (``cli.py``) and ``coopac sweep``
(``sweep.py``), which both build on it and so need not import each other. ``train_setup`` builds
``coopac train``'s configuration once: a resumed run's recorded config, or ``--config`` file, preset and
flags, in that order of precedence from low to high; ``coopac.plan.build`` settles it and plans the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import typing

from coopac import presets, rundir
from coopac.config import Config, parse_seeds
from coopac.errors import UserError


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2 (via :class:`UserError`)."""

    def error(self, message: str):  # one line, status 2 (argparse's own default prints the usage too)
        raise UserError(message)


def add_stop_by_flag(p, what: str) -> None:
    """``--stop-by WHEN`` (a deadline, seconds since the epoch once parsed: ``coopac.stopping``)."""
    from coopac.stopping import parse_deadline

    p.add_argument(
        "--stop-by",
        type=parse_deadline,
        default=None,
        metavar="WHEN",
        help=f"{what}: a duration (90m, 2h30m), a clock time (13:25, its next occurrence) or an ISO date and "
        "time; SIGTERM stops the same way. --resume continues bit-exactly",
    )


def int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",")]  # an empty entry ("256,,256") is an error, not skipped
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def strict_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        try:
            value = float(text)  # accept 1e6 / 1000000.0, not 1.5
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not value.is_integer():
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        return int(value)


def key_value(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name, value = text.split("=", 1)
    return name.strip(), value.strip()


def add_config_flags(parser: argparse.ArgumentParser, skip: tuple = ()) -> None:
    """One flag per Config field (``hidden`` -> ``--hidden 256,256``), default None so that only the flags given
    override a base configuration; ``skip`` names fields the caller spells its own way."""
    hints = typing.get_type_hints(Config)
    defaults = Config()
    for f in dataclasses.fields(Config):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        help_text = f.metadata.get("help", "")
        default = getattr(defaults, f.name)
        kind = hints[f.name]
        if f.name == "seeds":
            parser.add_argument(flag, type=parse_seeds, default=None, help=f"{help_text} (default: 0)")
        elif f.name == "imports":
            from coopac.plugins import add_flag

            add_flag(parser)
        elif f.name == "method_args":
            parser.add_argument(
                "--method-arg",
                dest="method_args",
                type=key_value,
                action="append",
                default=None,
                metavar="NAME=VALUE",
                help=help_text,
            )
        elif kind is bool:
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=None, help=f"{help_text} (default: {default})"
            )
        elif f.name in ("hidden", "value_hidden"):
            parser.add_argument(
                flag, type=int_list, default=None, help=f"{help_text} (default: {','.join(map(str, default))})"
            )
        else:
            base = kind if kind in (int, float, str) else typing.get_args(kind)[0]
            parsers: dict[typing.Any, typing.Callable[[str], typing.Any]] = {
                int: strict_int,
                float: finite_float,
                str: str,
            }
            conv = parsers[base]
            parser.add_argument(flag, type=conv, default=None, help=f"{help_text} (default: {default})")


def flag_values(args: argparse.Namespace) -> dict[str, typing.Any]:
    """The Config fields set by a flag on this command line, with their values."""
    values = {f.name: getattr(args, f.name, None) for f in dataclasses.fields(Config)}
    return {k: dict(v) if k == "method_args" else v for k, v in values.items() if v is not None}


def given_fields(args: argparse.Namespace) -> set:
    """The Config fields set by a flag on this command line."""
    return set(flag_values(args))


def config_from_args(args: argparse.Namespace, base: Config | None = None) -> Config:
    """``base`` (default: the defaults) with every Config flag that was given set on it."""
    return dataclasses.replace(base or Config(), **flag_values(args))


def train_setup(args: argparse.Namespace) -> tuple[Config, dict, dict]:
    """``coopac train``'s Config (the recorded config on ``--resume``, else the ``--config`` file < the
    env's preset < the flags), the fields of its ``plan.RunOptions`` (the plan settles the config) and how
    the ``Trainer`` shows the run (``progress``, ``tensorboard``)."""
    given = flag_values(args)
    display = dict(
        progress=not args.no_progress and sys.stderr.isatty(),  # a log file gets no bar redrawn in it
        tensorboard=not args.no_tensorboard,
    )
    options = dict(
        max_memory=None if args.max_memory in ("none", "off") else args.max_memory,
        track=args.track,
        video_every=args.video_every,
        stop_at=args.stop_at,
        keep_checkpoints=args.keep_checkpoints,
        stop_by=args.stop_by,
        mirror=args.mirror,
    )
    if args.resume is None:
        base, file_keys = load_config_file(args.config) if args.config else (Config(), set())
        cfg = presets.apply(dataclasses.replace(base, **given), set(given) | file_keys)
        return cfg, dict(options, overwrite=args.overwrite), display
    from coopac.resume import resumed_config

    cfg, run_root = resumed_config(args.resume)
    if set(given) - {"steps"}:
        raise UserError(
            "--resume takes the configuration from RUN_DIR/config.json; drop the other flags "
            "(--steps N alone extends the budget)"
        )
    extend_from = None  # --steps N: the run's budget grows from its recorded one
    if args.steps is not None and args.steps != cfg.steps:
        if args.steps < cfg.steps:
            raise UserError(
                f"--steps {args.steps} is below the run's budget ({cfg.steps}): a budget can only grow; to "
                "stop earlier, resume with --stop-at"
            )
        extend_from, cfg = cfg.steps, dataclasses.replace(cfg, steps=args.steps)
    return cfg, dict(options, resume=True, run_root=run_root, extend_from=extend_from), display


def load_config_file(path: str) -> tuple[Config, set]:
    """A JSON object of Config fields (parsed with json: no code runs), and the keys it gives."""
    if not os.path.isfile(path):
        raise UserError(f"--config {path!r} is not a file")
    try:
        data = rundir.read_json(path)
    except UserError as exc:
        raise UserError(f"--config {path!r}: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"--config {path!r} must hold a JSON object of config fields, got {type(data).__name__}")
    try:
        cfg = Config.from_dict(data)
        cfg._check_types()  # the file's own values, even those a flag will override
    except (TypeError, UserError) as exc:
        raise UserError(f"--config {path!r}: {exc}") from None
    return cfg, set(data)
