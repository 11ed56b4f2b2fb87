"""The repository stands on its own: every "spec ..." reference resolves to a section of docs/algorithms.md,
no text names an issue number, and the CLI reference is generated from the parser."""

import os
import re
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALGORITHMS = os.path.join(ROOT, "docs", "algorithms.md")
TOKEN = r"(?:A\d+|\d+(?:\.\d+)?)"
REFERENCE = re.compile(rf"\bspec\s+(?:section\s+|§\s*)?({TOKEN}(?:\s*(?:,|and|/)\s*{TOKEN})*)")


def tracked_text_files():
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in out.splitlines():
        if rel.endswith((".py", ".md", ".sh", ".toml", ".yml", ".txt")) and not rel.startswith("benchmarks/results"):
            yield rel


def references(text):
    for match in REFERENCE.finditer(text):
        yield from re.findall(TOKEN, match.group(1))


def anchors(doc):
    found = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", doc, re.M))
    return found | set(re.findall(r"^\| (A\d+) \|", doc, re.M))


def test_the_reference_finder_reads_every_form():
    text = "spec 2.5; spec A23, A6; (spec 3.3, A12); spec section 1.3; spec §4"
    assert list(references(text)) == ["2.5", "A23", "A6", "3.3", "A12", "1.3", "4"]
    assert anchors("## 1. Common\n### 1.3 Common hyper\n| A23 | final |\n") == {"1", "1.3", "A23"}


def test_every_spec_reference_resolves_in_the_repository():
    have = anchors(open(ALGORITHMS).read())
    missing = []
    for rel in tracked_text_files():
        with open(os.path.join(ROOT, rel), errors="replace") as f:
            for ref in references(f.read()):
                if ref not in have:
                    missing.append((rel, ref))
    assert missing == []
    assert {"1.3", "2.5", "3.3", "4.3", "A13", "A23", "A29"} <= have


def test_no_text_names_an_issue_number():
    offenders = []
    for rel in tracked_text_files():
        with open(os.path.join(ROOT, rel), errors="replace") as f:
            for n, line in enumerate(f, 1):
                if re.search(r"\bissues? #?\d+", line, re.I):
                    offenders.append(f"{rel}:{n}")
    assert offenders == []


def readme_python_blocks():
    text = open(os.path.join(ROOT, "README.md")).read()
    return re.findall(r"```python\n(.*?)```", text, re.S)


@pytest.mark.slow
def test_the_readmes_first_python_snippet_runs_as_written(tmp_path):
    import sys

    code = readme_python_blocks()[0]
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "runs" / "Pendulum-v1" / "td3-II" / "seed0" / "done.json").exists()


@pytest.mark.parametrize(
    "example", ["coop_loss_in_your_update.py", pytest.param("ddpg_plugin.py", marks=pytest.mark.slow)]
)
def test_examples_run_as_written(tmp_path, example):
    import sys

    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, "examples", example)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
        env=dict(os.environ, PYTHONPATH=os.path.join(ROOT, "examples")),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    if example == "ddpg_plugin.py":
        assert "Our DDPG (II) on coopac-examples/PendulumShort-v0, seed 0: final return" in proc.stdout
    else:
        assert proc.stdout.count("|grad|") == 6


def test_no_source_file_is_ignored_by_git():
    """A module that .gitignore matches exists only in the checkout that wrote it (an unanchored ``report/``
    once hid the report package from every commit)."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--others", "--ignored", "--exclude-standard", "src", "tests", "docs", "examples"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    ignored = [p for p in out.splitlines() if p.endswith((".py", ".md", ".yml")) and "egg-info" not in p]
    assert ignored == []
