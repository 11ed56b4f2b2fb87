"""The committed evidence: no machine's paths in it, and (slow) its first rows reproduce bit for bit."""

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from coopac import resources, rundir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
# an absolute path in text: a slash after a space, quote, '=' or '(' (or the line's start), two segments deep
ABSOLUTE = re.compile(r"""(?:^|[\s"'=(])(/[\w.-]+/[\w.-]+)""", re.M)


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def test_no_committed_result_names_an_absolute_path():
    offenders = []
    for here, _, files in os.walk(RESULTS):
        for name in files:
            path = os.path.join(here, name)
            if name.endswith(".png"):
                continue
            with open(path, errors="replace") as f:
                text = f.read()
            if name.endswith(".json"):
                offenders += [(path, s) for s in _strings(json.loads(text)) if os.path.isabs(s)]
            else:
                offenders += [(path, m) for m in ABSOLUTE.findall(text)]
    assert offenders == []


def test_the_path_check_finds_an_absolute_path():
    assert ABSOLUTE.findall('saved /work/main/x.json; "out": "/tmp/lr10"') == ["/work/main", "/tmp/lr10"]
    assert ABSOLUTE.findall("12.0 ms/step, 3 steps/s, runs/coop-td3-100k/x") == []


# (campaign, seed directory) of the committed seeds that a rerun must reproduce row for row, on the CPU kind
# (rundir.cpu_kind) and CPU count (resources.xla_cpus) that made them; the first three predate those records
# and were made and rerun on 2-CPU AVX-512 machines, SW seed 1 records a 2-CPU AVX2 machine
LEGACY_CPU = "x86_64-avx512"
LEGACY_CPUS = 2
REPRODUCED = [
    ("td3-paper-100k", "HalfCheetah-v5/td3/seed0"),
    ("coop-td3-100k", "HalfCheetah-v5/td3-II/seed0"),
    ("paper", "HalfCheetah-v5/sw/seed0"),
    ("paper", "HalfCheetah-v5/sw/seed1"),  # made on AVX2: the guard runs on either CPU kind
    ("coop-darc-100k", "HalfCheetah-v5/darc-I/seed4"),  # AVX2: the guard of Implementation I
]
PINNED = ("mujoco", "jax", "gymnasium", "numpy")  # the versions a bit-exact rerun needs (constraints.txt)


def _installed(package: str) -> str:
    from importlib.metadata import version

    return version(package)


def _constraints() -> dict:
    with open(os.path.join(ROOT, "constraints.txt")) as f:
        pairs = [line.split("#")[0].strip().split("==") for line in f]
    return {p[0]: p[1] for p in pairs if len(p) == 2}


def test_constraints_pin_the_versions_of_the_committed_evidence():
    """constraints.txt (what scripts/_venv.sh and CI install) names the versions every committed run
    recorded, so a fresh checkout reproduces the evidence; a campaign on other versions shows up here."""
    recorded = set()
    for dirpath, _, files in os.walk(os.path.join(RESULTS, "mujoco")):
        if "config.json" in files:
            versions = json.load(open(os.path.join(dirpath, "config.json")))["versions"]
            recorded.add(tuple(versions[p] for p in PINNED))
    pins = _constraints()
    assert recorded == {tuple(pins[p] for p in PINNED)}


@pytest.mark.slow
@pytest.mark.optimized  # the rows were computed by optimised programs
@pytest.mark.parametrize("campaign, seed_dir", REPRODUCED, ids=[f"{c}:{d}" for c, d in REPRODUCED])
def test_committed_results_reproduce(tmp_path, campaign, seed_dir):
    """A committed seed rerun from its config.json up to its first evaluation after learning began (the
    warm-up plus one evaluation period: that row carries the losses and Q of the update) gives its
    metrics.csv rows exactly (every column, every digit). A change that breaks this changes the numbers:
    say why in the commit, and regenerate nothing silently."""
    src = os.path.join(RESULTS, "mujoco", campaign, seed_dir)
    record = json.load(open(os.path.join(src, "config.json")))
    other = {p: (_installed(p), record["versions"][p]) for p in PINNED if _installed(p) != record["versions"][p]}
    if other:  # numbers are promised bit for bit only with the recorded versions (constraints.txt)
        pytest.skip(f"installed versions differ from the run's: {other}; pip install -c constraints.txt -e .")
    made_on = record["versions"].get("cpu", LEGACY_CPU)
    if rundir.cpu_kind() != made_on:  # XLA's kernels round differently on another kind of CPU
        pytest.skip(f"the run was made on an {made_on} CPU, this is {rundir.cpu_kind()}: its last bits differ")
    cpus, here = record["versions"].get("cpus", LEGACY_CPUS), len(resources.allowed_cpus())
    if cpus != here:  # XLA partitions its loops by the CPUs it may use
        pytest.skip(f"the run was made with {cpus} CPUs for XLA, this process has {here}: its last bits differ")
    cfg = dict(
        record["config"], seeds=[record["seed"]], out=str(tmp_path / "runs")
    )  # steps kept: SW's schedule reads it
    period = cfg["eval_every"]
    rerun = -(-cfg["warmup"] // period) * period + period  # the first evaluation row after an update
    with open(os.path.join(src, "metrics.csv")) as f:
        header, *rows = f.read().splitlines()
    expected = [r for r in rows if int(r.split(",")[0]) <= rerun]
    assert len(expected) == rerun // period, f"the committed seed has not reached {rerun} steps"
    assert expected[-1].split(",")[header.split(",").index("critic_loss")] != "", "no update before the row"
    path = tmp_path / "config.json"
    path.write_text(json.dumps(cfg))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "coopac",
            "train",
            "--config",
            str(path),
            "--no-progress",
            "--no-tensorboard",
            "--checkpoint-every",
            "0",
            "--stop-at",
            str(rerun),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = os.path.join(cfg["out"], seed_dir)
    with open(os.path.join(run, "metrics.csv")) as f:
        new_header, *new_rows = f.read().splitlines()
    assert new_header == header
    assert new_rows == expected
    shutil.rmtree(cfg["out"])


REPORTED = sorted(os.listdir(os.path.join(ROOT, "docs", "mujoco")))


def test_every_committed_campaign_has_its_report():
    assert REPORTED == sorted(os.listdir(os.path.join(RESULTS, "mujoco")))


@pytest.mark.slow
@pytest.mark.parametrize("campaign", REPORTED)
def test_committed_reports_are_rebuilt_from_the_committed_results(tmp_path, monkeypatch, campaign):
    """docs/mujoco/<campaign> is what `coopac report benchmarks/results/mujoco/<campaign>` writes now, text
    byte for byte (tables, aggregates, report.md) and the same figures: rows committed without rebuilding the
    report, or a change to the report's code, fail here. Rebuild with the command in docs/results-mujoco.md."""
    from coopac.report import make_report

    monkeypatch.chdir(ROOT)  # report.md names the root as it is given
    committed = os.path.join("docs", "mujoco", campaign)
    written = make_report(os.path.join("benchmarks", "results", "mujoco", campaign), str(tmp_path))
    assert sorted(written) == sorted(os.listdir(committed))
    for name in sorted(written):
        if not name.endswith(".png"):  # figures: their pixels depend on the fonts and matplotlib installed
            with open(os.path.join(committed, name)) as old, open(written[name]) as new:
                assert new.read() == old.read(), f"{committed}/{name} is not what the report writes now"


def _quote_pages():
    import importlib.util

    spec = importlib.util.spec_from_file_location("quote_pages", os.path.join(ROOT, "benchmarks", "quote_pages.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# A number a person typed about the results: a return with its decimals (11012.1), a signed difference
# (+546), a p-value or probability (0.84). Protocol constants (256-256, 1e-3, 0.2, 10k) are none of these.
TYPED_RESULT = re.compile(r"\b\d{3,}\.\d|(?<![\w.])[+−]\d{2,}|\b0\.\d{2,}")


@pytest.mark.parametrize("page", ["README.md", os.path.join("docs", "results-mujoco.md")])
def test_the_pages_quote_the_committed_reports_and_type_no_result(page):
    """Every result README.md and docs/results-mujoco.md show is a block quoted from a committed report
    (which the slow test above rebuilds from the rows), equal to that file now; outside the quotes (and code
    blocks) neither page types a result. Refresh with `python benchmarks/quote_pages.py`."""
    pages = _quote_pages()
    text = open(os.path.join(ROOT, page)).read()
    refreshed, stale = pages.refresh(text)
    assert stale == [] and refreshed == text
    assert pages.BLOCK.search(text), "the page quotes no report"
    prose = pages.outside_quotes(text)
    if page == "README.md":
        prose = prose.split("## Results", 1)[1].split("\n## ", 1)[0]
    assert TYPED_RESULT.findall(prose) == []


def test_the_typed_result_check_finds_typed_results():
    found = TYPED_RESULT.findall("SW ends at 11012.1, +546 above, P(X>Y) 0.84 [0.40, 1.00]")
    assert found == ["11012.1", "+546", "0.84", "0.40"]
    assert TYPED_RESULT.findall("256-256 networks, Adam 1e-3, noise 0.2, 10k steps, -v5, 5 seeds") == []


def test_a_quote_block_that_differs_from_its_file_is_stale(tmp_path):
    pages = _quote_pages()
    block = "<!-- quote: docs/mujoco/coop-darc-100k/summary.md -->\n| typed by hand |\n<!-- /quote -->\n"
    refreshed, stale = pages.refresh("text\n" + block)
    assert stale == ["docs/mujoco/coop-darc-100k/summary.md"]
    assert open(os.path.join(ROOT, "docs", "mujoco", "coop-darc-100k", "summary.md")).read().strip() in refreshed
