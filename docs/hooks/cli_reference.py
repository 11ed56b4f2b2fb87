"""MkDocs hook: replace ``<!-- coopac-cli-reference -->`` in a page with every subcommand's ``--help``, taken
from coopac's own argparse parser when the site is built (so the reference cannot drift from the code)."""

import argparse
import os

MARKER = "<!-- coopac-cli-reference -->"


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def reference() -> str:
    os.environ["COLUMNS"] = "110"  # argparse wraps help to this width
    from coopac.cli import ALL, build_parser

    parser = build_parser(ALL)
    parts = ["### coopac", "", "```text", parser.format_help().rstrip(), "```", ""]
    for name, sub in _subparsers(parser):
        parts += [f"### coopac {name}", "", "```text", sub.format_help().rstrip(), "```", ""]
        for child, subsub in _subparsers(sub):
            parts += [f"#### coopac {name} {child}", "", "```text", subsub.format_help().rstrip(), "```", ""]
    return "\n".join(parts)


def on_page_markdown(markdown, page, config, files):
    return markdown.replace(MARKER, reference()) if MARKER in markdown else markdown
