"""The results the pages show are quoted from the committed reports, never typed: README.md and
docs/results-mujoco.md hold blocks

    <!-- quote: docs/mujoco/<campaign>/summary.md -->
    ...the file's text, as `coopac report` wrote it...
    <!-- /quote -->

(``bullets`` after the path: only the file's lines that start with "- ", e.g. a report's readings).

    python benchmarks/quote_pages.py          # rewrite every block from its file
    python benchmarks/quote_pages.py --check  # exit 1 naming each block that differs (what a test runs)

The reports themselves are rebuilt from the committed rows by a test (tests/test_results.py), so a page's
numbers and readings follow the rows or the tests fail.
"""

from __future__ import annotations

import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAGES = ("README.md", os.path.join("docs", "results-mujoco.md"))
BLOCK = re.compile(r"(<!-- quote: (\S+)( bullets)? -->\n)(.*?)(<!-- /quote -->)", re.S)


def quoted(path: str, bullets: bool) -> str:
    with open(os.path.join(ROOT, path)) as f:
        text = f.read()
    if bullets:
        text = "".join(line for line in text.splitlines(keepends=True) if line.startswith("- "))
    return "\n" + text.strip("\n") + "\n\n"  # blank lines around: Markdown ends the comment's HTML block


def refresh(text: str) -> tuple[str, list[str]]:
    """``text`` with every block refilled from its file, and the paths whose blocks changed."""
    changed = []

    def fill(m: re.Match) -> str:
        new = quoted(m.group(2), bool(m.group(3)))
        if new != m.group(4):
            changed.append(m.group(2))
        return m.group(1) + new + m.group(5)

    return BLOCK.sub(fill, text), changed


def outside_quotes(text: str) -> str:
    """The page's text less its quote blocks and code blocks (what people wrote)."""
    text = BLOCK.sub("", text)
    return re.sub(r"```.*?```", "", text, flags=re.S)


def main(argv: list[str]) -> int:
    check = "--check" in argv
    stale = []
    for page in PAGES:
        path = os.path.join(ROOT, page)
        with open(path) as f:
            text = f.read()
        new, changed = refresh(text)
        stale += [f"{page}: {c}" for c in changed]
        if changed and not check:
            with open(path, "w") as f:
                f.write(new)
    for line in stale:
        print(("stale quote " if check else "refreshed ") + line)
    return 1 if check and stale else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
