"""Flags from the configuration: one home for turning :class:`coopac.config.Config` fields into argparse flags
and back, and for the value parsers they use, shared by ``coopac train`` (``cli.py``) and ``coopac sweep``
(``sweep.py``), which both build on it and so need not import each other.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import typing

from coopac.config import Config, parse_seeds
from coopac.errors import UserError


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2 (via :class:`UserError`)."""

    def error(self, message: str):  # one line, status 2 (argparse's own default prints the usage too)
        raise UserError(message)


def add_command(sub, name: str, help: str, doc: str) -> argparse.ArgumentParser:
    """A subcommand whose ``--help`` shows ``doc`` (its module's docstring) as written."""
    return sub.add_parser(name, help=help, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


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
            conv = {int: strict_int, float: finite_float, str: str}[base]
            parser.add_argument(flag, type=conv, default=None, help=f"{help_text} (default: {default})")


def given_fields(args: argparse.Namespace) -> set:
    """The Config fields set by a flag on this command line."""
    return {f.name for f in dataclasses.fields(Config) if getattr(args, f.name, None) is not None}


def config_from_args(args: argparse.Namespace, base: Config | None = None) -> Config:
    """``base`` (default: the defaults) with every Config flag that was given set on it."""
    changes = {}
    for f in dataclasses.fields(Config):
        value = getattr(args, f.name, None)
        if value is not None:
            changes[f.name] = dict(value) if f.name == "method_args" else value
    return dataclasses.replace(base or Config(), **changes)
