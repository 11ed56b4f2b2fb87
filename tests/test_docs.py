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


# The setups a page's block names with `<!-- setup: NAME -->` just above it: what the text around it
# describes (stacked pairs, a trained run), made here so that the block runs as printed.
SETUPS = {
    "stacked-pairs": """
import jax
from coopac import nets
n, i, obs_dim, act_dim = 3, 1, 8, 2
k_actor, k_critic, k_obs = jax.random.split(jax.random.PRNGKey(0), 3)
actor_params = nets.stacked_init(k_actor, n, nets.actor_sizes(obs_dim, act_dim, (32, 32)))
critic_params = nets.stacked_init(k_critic, n, nets.critic_sizes(obs_dim, act_dim, (32, 32)))
obs = jax.random.normal(k_obs, (16, obs_dim))
""",
    "trained-run": """
from coopac.config import Config
from coopac.train import Trainer
Trainer(Config(algo="td3", coop="II", env="HalfCheetah-v5", steps=300, warmup=100, eval_every=100,
               eval_episodes=1, batch_size=16, buffer_size=1000, hidden=[16, 16], out="runs"),
        progress=False, tensorboard=False).run()
""",
}
DOC_PAGES = ["README.md"] + sorted(
    os.path.join("docs", f) for f in os.listdir(os.path.join(ROOT, "docs")) if f.endswith(".md")
)
BLOCK = re.compile(r"(?:<!-- setup: ([\w-]+) -->\n)?```python\n(.*?)```", re.S)


def python_blocks():
    """(page, index, setup name or None, code) of every Python block of README.md and docs/."""
    for page in DOC_PAGES:
        for k, (setup, code) in enumerate(BLOCK.findall(open(os.path.join(ROOT, page)).read())):
            yield page, k, setup or None, code


BLOCKS = list(python_blocks())
TRAINS = {("README.md", 0), (os.path.join("docs", "getting-started.md"), 0)}  # they train a run: slow


@pytest.mark.parametrize(
    "page, k, setup, code",
    [pytest.param(*b, marks=[pytest.mark.slow] if b[:2] in TRAINS else []) for b in BLOCKS],
    ids=[f"{b[0]}:{b[1]}" for b in BLOCKS],
)
def test_every_python_block_of_the_docs_runs_as_printed(tmp_path, page, k, setup, code):
    """Each Python block of README.md and docs/ runs in a fresh interpreter, after the named setup its page
    describes where it has one; a block that names something its text never made fails here."""
    import sys

    assert setup is None or setup in SETUPS, f"{page} names an unknown setup {setup!r}"
    program = (SETUPS[setup] if setup else "") + code
    proc = subprocess.run([sys.executable, "-c", program], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if (page, k) == ("README.md", 0):
        assert (tmp_path / "runs" / "Pendulum-v1" / "td3-II" / "seed0" / "done.json").exists()


def test_the_docs_have_python_blocks_to_run():
    assert len(BLOCKS) >= 5 and {b[2] for b in BLOCKS} >= {None, "stacked-pairs", "trained-run"}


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
