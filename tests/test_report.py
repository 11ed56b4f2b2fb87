"""The report on synthetic run directories with known metrics: numbers by hand and by rliable directly."""

import csv
import io
import json
import math
import os
import re
import shutil
import sys

import numpy as np
import pytest

from coopac import report

HEADER = "step,return_mean,return_std\n"


def write_run(root, env, label, algo, coop, seed, steps, eval_every, returns, done=True, **settings):
    d = os.path.join(root, env, label, f"seed{seed}")
    os.makedirs(d)
    cfg = {
        "env": env,
        "algo": algo,
        "coop": coop,
        "pairs": None,
        "steps": steps,
        "eval_every": eval_every,
        "out": f"/somewhere/{label}",
        "seeds": [seed],
        **settings,
    }
    json.dump({"config": cfg, "seed": seed}, open(os.path.join(d, "config.json"), "w"))
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write(HEADER)
        for i, r in enumerate(returns):
            f.write(f"{(i + 1) * eval_every},{r},0.0\n")
    if done:
        json.dump({"final_return": 0}, open(os.path.join(d, "done.json"), "w"))
    return d


@pytest.fixture
def runs(tmp_path):
    root = str(tmp_path / "runs")
    # steps 1000, eval every 50: the final window is the last 100 steps = the evaluations at 950 and 1000
    pre = [0.0] * 18
    data = {
        ("HalfCheetah-v5", "none"): {0: [10, 20], 1: [30, 40]},
        ("HalfCheetah-v5", "I"): {0: [50, 50], 1: [60, 70]},
        ("Hopper-v5", "none"): {0: [1, 3], 1: [5, 7]},
        ("Hopper-v5", "I"): {0: [2, 2], 1: [4, 4]},
    }
    for (env, coop), seeds in data.items():
        label = "darc" if coop == "none" else f"darc-{coop}"
        for seed, tail in seeds.items():
            write_run(root, env, label, "darc", coop, seed, 1000, 50, pre + tail)
    return root


def test_table_cells_by_hand(runs):
    rows, envs = report.table(report.scan(runs), ("none", "I", "II"), "none", bold="mean")
    assert envs == ["HalfCheetah-v5", "Hopper-v5"]
    cells = {(row.name, env): c for row in rows for env, c in row.cells.items()}
    base = cells[("DARC", "HalfCheetah-v5")]
    assert base.mean == pytest.approx(25.0)
    assert base.std == pytest.approx(math.sqrt((15**2 + 5**2 + 5**2 + 15**2) / 4))  # pooled, population std
    assert base.seed_std == pytest.approx(10.0)  # finals 15 and 35
    assert cells[("Our DARC (I)", "HalfCheetah-v5")].mean == pytest.approx(57.5)
    better = {row.name: row.better for row in rows}
    assert better["Our DARC (I)"] == {"HalfCheetah-v5": True, "Hopper-v5": False}  # 3 < 4 on Hopper
    # two seeds per cell: a difference, but no interval below --min-seeds 3, so no bold by interval
    rows, _ = report.table(report.scan(runs), ("none", "I", "II"), "none")
    name, better, diffs = rows[1].name, rows[1].better, rows[1].diffs
    assert name == "Our DARC (I)" and better == {"HalfCheetah-v5": False, "Hopper-v5": False}
    assert diffs["HalfCheetah-v5"].diff == pytest.approx(32.5) and diffs["HalfCheetah-v5"].lo is None


def test_markdown_latex_csv_and_figures(runs, tmp_path):
    out = str(tmp_path / "rep")
    written = report.make_report(runs, out, reps=200, min_seeds=2, bold="mean", normalise="minmax")
    md = open(written["table1.md"]).read()
    assert "| DARC | 25.00 ± 11.18 | 4.00 ± 2.24 |" in md
    assert "**57.50 ± 8.29**" in md and "budget 1,000" in md and "last 10% of each run's budget" in md
    assert "\\textbf{57.50 $\\pm$ 8.29 (+32.5 [" in open(written["table1.tex"]).read()
    assert "std_over_seed_finals" in open(written["table1.csv"]).read()
    for name in ("curves_darc.png", "profiles.png", "report.md"):
        assert os.path.getsize(written[name]) > 1000 or name == "report.md"
    assert sorted(written) == sorted(os.listdir(out))  # every file it writes, and only those


def test_per_seed_finals_by_hand(runs):
    """seeds.md and seeds.csv: every seed's final return (the last 10% of its budget; of the steps reached
    while it is going), in the tables' order, and each cell's mean over its finished seeds."""
    write_run(runs, "HalfCheetah-v5", "darc-I", "darc", "I", 2, 1000, 50, [0.0] * 7 + [12.0], done=False)
    scanned = report.scan(runs)  # seed 2 at 400 of 1000: its window is the evaluation at 400 alone
    md = report.seeds_markdown(scanned).splitlines()
    assert md[2] == "| Method | Env | seed 0 | seed 1 | seed 2 | mean |"
    assert md[4:] == [
        "| DARC | HalfCheetah-v5 | 15.0 | 35.0 | — | 25.0 (2) |",
        "| Our DARC (I) | HalfCheetah-v5 | 50.0 | 65.0 | 12.0* (at 400) | 57.5 (2) |",
        "| DARC | Hopper-v5 | 2.0 | 6.0 | — | 4.0 (2) |",
        "| Our DARC (I) | Hopper-v5 | 2.0 | 4.0 | — | 3.0 (2) |",
    ]
    rows = list(csv.DictReader(io.StringIO(report.seeds_csv(scanned, runs))))
    assert [(r["method"], r["env"][:3], r["seed"]) for r in rows] == [
        ("DARC", "Hal", "0"),
        ("DARC", "Hal", "1"),
        ("Our DARC (I)", "Hal", "0"),
        ("Our DARC (I)", "Hal", "1"),
        ("Our DARC (I)", "Hal", "2"),
        ("DARC", "Hop", "0"),
        ("DARC", "Hop", "1"),
        ("Our DARC (I)", "Hop", "0"),
        ("Our DARC (I)", "Hop", "1"),
    ]
    fields = ("steps", "reached", "finished", "final_return", "window_evaluations", "last_return", "run")
    assert tuple(rows[0][k] for k in fields) == ("1000", "1000", "1", "15.0", "2", "20.0", "HalfCheetah-v5/darc/seed0")
    assert tuple(rows[4][k] for k in fields) == ("1000", "400", "0", "12.0", "1", "12.0", "HalfCheetah-v5/darc-I/seed2")


def test_iqm_and_probability_of_improvement_match_rliable_and_hand(runs):
    from rliable import metrics

    agg = report.aggregates(report.scan(runs), reps=500, min_seeds=2, normalise="minmax")
    # min-max per env: HalfCheetah finals 15, 35, 50, 65 -> (x - 15) / 50; Hopper 2, 6, 2, 4 -> (x - 2) / 4
    base = np.array([[0.0, 0.0], [0.4, 1.0]])  # [seeds, tasks (HalfCheetah, Hopper)]
    coop = np.array([[0.7, 0.0], [1.0, 0.5]])
    assert agg["iqm"]["none"][0] == pytest.approx(metrics.aggregate_iqm(base))
    assert agg["iqm"]["I"][0] == pytest.approx(np.mean([0.5, 0.7]))  # middle two of 0, 0.5, 0.7, 1.0
    # P(I > none): HalfCheetah every coop seed beats every base seed -> 1; Hopper: 0 vs {0, 1} -> 0.5 * 0.5 tie
    # ... (0 > 0 tie = .5, 0 > 1 no, .5 > 0 yes, .5 > 1 no) -> 1.5 / 4
    hand = (1.0 + 1.5 / 4) / 2
    assert agg["poi"]["I > none"][0] == pytest.approx(hand)
    assert agg["poi"]["I > none"][0] == pytest.approx(metrics.probability_of_improvement(coop, base))
    lo, hi = agg["poi"]["I > none"][1:]
    assert lo <= hand <= hi


def test_a_variant_over_fewer_tasks_than_the_base_says_so(tmp_path):
    """Table 1 has no Our N-Step (II): over SW and N-Step, II's IQM and P(II > none) cover SW's task only, and
    the aggregates say which, beside a tasks column; none's covers both."""
    root = str(tmp_path / "runs")
    for seed, (sw, sw2, ns) in enumerate([(2.0, 3.0, 4.0), (4.0, 5.0, 6.0), (6.0, 7.0, 8.0)]):
        write_run(root, "Hopper-v5", "sw", "sw", "none", seed, 1000, 100, [0.0] * 9 + [sw])
        write_run(root, "Hopper-v5", "sw-II", "sw", "II", seed, 1000, 100, [0.0] * 9 + [sw2])
        write_run(root, "Hopper-v5", "nstep", "nstep", "none", seed, 1000, 100, [0.0] * 9 + [ns])
    agg = report.aggregates(report.scan(root), reps=100, min_seeds=3, normalise="none")
    assert agg["covers"] == {
        "none": [("Hopper-v5", "nstep"), ("Hopper-v5", "sw")],
        "II": [("Hopper-v5", "sw")],
        "II > none": [("Hopper-v5", "sw")],
    }
    assert agg["iqm"]["II"][0] == pytest.approx(5.0)  # the IQM of 3, 5, 7 (rliable's trimmed mean): 5
    assert agg["poi"]["II > none"][0] == pytest.approx(6 / 9)  # 3 > 2; 5 > 2, 4; 7 > 2, 4, 6: 6 of 9 pairs
    md = report.aggregates_markdown(agg)
    assert "Over fewer tasks than the base" in md and "II: Hopper-v5 sw (1 of 2)" in md
    assert "| none | 2 |" in md and "| II | 1 |" in md and "| II > none | 1 |" in md


def test_coop_runs_without_their_base_method_report_without_comparison(tmp_path):
    root = str(tmp_path / "runs")
    write_run(root, "Hopper-v5", "sd3-II", "sd3", "II", 0, 1000, 50, [0.0] * 18 + [3.0, 5.0])
    write_run(root, "Hopper-v5", "gd3-II", "gd3", "II", 0, 1000, 50, [0.0] * 18 + [1.0, 1.0])
    agg = report.aggregates(report.scan(root), reps=100, min_seeds=1, normalise="minmax")
    assert agg["poi"] == {} and set(agg["iqm"]) == {"II"}  # nothing to compare against, still aggregated
    md = open(report.make_report(root, str(tmp_path / "rep"), reps=100)["table1.md"]).read()
    assert "| Our SD3 (II) | 4.00 ± 1.00 |" in md


def test_partial_runs_and_torn_lines(tmp_path):
    root = str(tmp_path / "runs")
    d = write_run(root, "Hopper-v5", "td3", "td3", "none", 0, 1000, 50, [1.0] * 9 + [3.0], done=False)
    with open(os.path.join(d, "metrics.csv"), "a") as f:
        f.write("550,4")  # a row cut by a crash
    write_run(root, "Hopper-v5", "td3-I", "td3", "I", 0, 1000, 50, [], done=False)  # nothing yet
    written = report.make_report(root, str(tmp_path / "rep"), reps=100)
    md = open(written["table1.md"]).read()
    # the torn row is ignored; window = last 10% of the 500 steps reached = the evaluation at 500
    assert "| TD3 | 3.00 (1 evaluation)* |" in md and "± 0.00" not in md
    assert "2 run(s) still going (at 0 to 500 steps)" in md


def test_paper_numbers_beside_ours_at_one_million(tmp_path):
    root = str(tmp_path / "runs")
    write_run(root, "Hopper-v5", "darc", "darc", "none", 0, 1_000_000, 100_000, [float(i) for i in range(10)])
    md = open(report.make_report(root, str(tmp_path / "rep"), reps=100)["table1.md"]).read()
    assert "3430.68 ± 304.60" in md and "-v2" in md


def test_report_on_nothing_is_a_clear_error(tmp_path, capsys):
    """No run: said so. Only runs it leaves out (a non-finite return): the first one and why, not "no run"."""
    from coopac.cli import main

    assert main(["report", str(tmp_path)]) == 2
    assert "no run directories" in capsys.readouterr().err
    for seed in (0, 1):
        write_run(tmp_path / "runs", "Hopper-v5", "darc", "darc", "none", seed, 300, 100, [1.0, 2.0, float("nan")])
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip()
    seed0 = os.path.join(str(tmp_path / "runs"), "Hopper-v5", "darc", "seed0", "metrics.csv")
    why = "non-finite return_mean at step 300; run left out"
    assert err == f"coopac: error: no usable run below {str(tmp_path / 'runs')!r}: {seed0}: {why} (and 1 more)"
    assert not (tmp_path / "rep").exists()
    for seed in (0, 1):  # bytes that are not text: damaged, or not coopac's rows
        (tmp_path / "runs" / "Hopper-v5" / "darc" / f"seed{seed}" / "metrics.csv").write_bytes(b"\x00\xff\xfe rows\n")
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip()
    why = "unreadable (not UTF-8 text (byte 1)); run left out"
    assert err == f"coopac: error: no usable run below {str(tmp_path / 'runs')!r}: {seed0}: {why} (and 1 more)"
    assert not (tmp_path / "rep").exists()
    os.unlink(seed0)
    os.mkdir(seed0)  # a directory in the file's place
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "rep")]) == 2
    assert f"{seed0}: unreadable (Is a directory); run left out (and 1 more)" in capsys.readouterr().err
    assert not (tmp_path / "rep").exists()


# -- statistics a reviewer can trust --------------------------------------------------------------------------
def three_seed_runs(root, env="Hopper-v5", algo="darc", base=(100.0, 200.0, 300.0), coop=(400.0, 500.0, 600.0)):
    """Three seeds of ``algo`` alone and with I; each seed's two final-window evaluations equal its value."""
    for variant, values in (("none", base), ("I", coop)):
        label = algo if variant == "none" else f"{algo}-{variant}"
        for seed, v in enumerate(values):
            write_run(root, env, label, algo, variant, seed, 1000, 50, [0.0] * 18 + [v, v])


def test_one_seed_report_has_no_aggregates_and_says_why(tmp_path):
    root = str(tmp_path / "runs")
    write_run(root, "Pendulum-v1", "td3", "td3", "none", 0, 1000, 50, [0.0] * 18 + [-151.0, -152.0])
    write_run(root, "Pendulum-v1", "td3-II", "td3", "II", 0, 1000, 50, [0.0] * 18 + [-150.0, -151.0])
    written = report.make_report(root, str(tmp_path / "rep"), reps=100)
    text = open(written["report.md"]).read()
    assert "Single runs" in text and "support no claim" in text
    assert "Aggregates (IQM, probability of improvement, performance profiles) are left out" in text
    assert "**IQM" not in text and "| II |" not in text and "profiles.png" not in written
    assert "**-150.50" not in text  # higher mean, one seed: not bold
    assert "no interval below --min-seeds" in text


def test_min_seeds_both_sides(tmp_path):
    root = str(tmp_path / "runs")
    three_seed_runs(root)
    assert set(report.aggregates(report.scan(root), reps=100, min_seeds=3)["iqm"]) == {"none", "I"}
    agg = report.aggregates(report.scan(root), reps=100, min_seeds=4)
    assert agg["iqm"] == {} and len(agg["left_out"]) == 2
    text = open(report.make_report(root, str(tmp_path / "rep4"), reps=100, min_seeds=4)["report.md"]).read()
    assert "need at least 4 seeds" in text and "most this report has is 3" in text
    text = open(report.make_report(root, str(tmp_path / "rep3"), reps=100, min_seeds=3)["report.md"]).read()
    assert "**Aggregates**" in text and "left out" not in text.split("**Aggregates**")[1].split("|")[0]


def test_three_seed_aggregates_equal_rliable_called_directly(tmp_path):
    from rliable import library as rly
    from rliable import metrics

    from coopac import stats

    root = str(tmp_path / "runs")
    three_seed_runs(root)
    agg = report.aggregates(report.scan(root), reps=300, min_seeds=3)
    # base normalisation by hand: random Hopper-v5 return r, base mean 200: (x - r) / (200 - r)
    r = stats.RANDOM_RETURNS["Hopper-v5"]
    base = ((np.array([100.0, 200.0, 300.0]) - r) / (200.0 - r))[:, None]
    coop = ((np.array([400.0, 500.0, 600.0]) - r) / (200.0 - r))[:, None]
    # the same calls as the report, in the same order; rliable's stratified bootstrap draws from NumPy's global
    # generator (not from random_state), which the report seeds for its calls (report.rliable_seeded)
    np.random.seed(0)
    rng = np.random.RandomState(0)
    point, ci = rly.get_interval_estimates(
        {"none": base, "I": coop}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=300, random_state=rng
    )
    for coop_name in ("none", "I"):
        assert agg["iqm"][coop_name][0] == pytest.approx(point[coop_name][0])
        assert agg["iqm"][coop_name][1:] == pytest.approx((ci[coop_name][0][0], ci[coop_name][1][0]))
    point, ci = rly.get_interval_estimates(
        {"I > none": [coop, base]},
        lambda x, y: np.array([metrics.probability_of_improvement(x, y)]),
        reps=300,
        random_state=rng,
    )
    assert agg["poi"]["I > none"][0] == pytest.approx(1.0) == pytest.approx(point["I > none"][0])
    assert agg["poi"]["I > none"][1:] == pytest.approx((ci["I > none"][0][0], ci["I > none"][1][0]))
    assert agg["references"][("Hopper-v5", "darc")] == (r, pytest.approx(200.0))
    again = report.aggregates(report.scan(root), reps=300, min_seeds=3)
    assert again["iqm"] == agg["iqm"] and again["poi"] == agg["poi"]  # a rebuilt report prints the same


def test_poi_statistic_is_rliables_to_the_last_bit():
    """The report's P(X > Y) per bootstrap sample (a count of pairs) is rliable's metric (scipy's
    Mann-Whitney U) exactly, with ties, equal columns, unequal run counts and several tasks; and by hand."""
    from rliable import metrics

    from coopac.report.aggregates import poi_statistic

    rng = np.random.default_rng(0)
    for trial in range(200):
        nx, ny, tasks = rng.integers(1, 7), rng.integers(1, 7), rng.integers(1, 4)
        x = rng.integers(0, 4, (nx, tasks)).astype(float)  # few values: many ties
        y = rng.integers(0, 4, (ny, tasks)).astype(float) if trial % 5 else x.copy()
        assert poi_statistic(x, y) == metrics.probability_of_improvement(x, y), (x, y)
    x, y = np.array([[3.0], [1.0], [2.0]]), np.array([[2.0], [0.0]])
    assert poi_statistic(x, y) == (1 + 1 + 0 + 1 + 0.5 + 1) / 6  # 3>2, 3>0, 1<2, 1>0, 2=2 (a half), 2>0


def test_normalisations_by_hand():
    from coopac import stats

    finals = {("E", "a", "none"): [10.0, 30.0], ("E", "a", "I"): [50.0], ("E", "b", "none"): [0.0, 100.0]}
    base, refs = stats.normalise(finals, "base", random_of=lambda env: -10.0)
    # task (E, a): random -10 -> 0, base mean 20 -> 1; task (E, b): base mean 50
    np.testing.assert_allclose(base[("E", "a", "none")], [20 / 30, 40 / 30])
    np.testing.assert_allclose(base[("E", "a", "I")], [60 / 30])
    np.testing.assert_allclose(base[("E", "b", "none")], [10 / 60, 110 / 60])
    assert refs == {("E", "a"): (-10.0, 20.0), ("E", "b"): (-10.0, 50.0)}
    minmax, _ = stats.normalise(finals, "minmax")
    np.testing.assert_allclose(minmax[("E", "a", "none")], [0.1, 0.3])
    np.testing.assert_allclose(minmax[("E", "a", "I")], [0.5])
    raw, _ = stats.normalise(finals, "none")
    np.testing.assert_allclose(raw[("E", "b", "none")], [0.0, 100.0])
    # a coop task without its base runs has no reference under "base": left out
    assert ("E", "c", "I") not in stats.normalise({("E", "c", "I"): [1.0]}, "base", random_of=lambda e: 0.0)[0]


def test_normalised_scores_do_not_move_when_an_unrelated_run_is_added(tmp_path):
    root = str(tmp_path / "runs")
    three_seed_runs(root)
    before, _, _ = report.normalised_finals(report.scan(root))
    # another method on the same env, and a far better run elsewhere
    write_run(root, "Hopper-v5", "td3", "td3", "none", 0, 1000, 50, [0.0] * 18 + [3000.0, 3000.0])
    write_run(root, "Walker2d-v5", "darc", "darc", "none", 0, 1000, 50, [0.0] * 18 + [900.0, 900.0])
    after, _, _ = report.normalised_finals(report.scan(root))
    for key, values in before.items():
        np.testing.assert_array_equal(values, after[key])
    minmax_before, _, _ = report.normalised_finals(report.scan(root), "minmax")
    write_run(root, "Hopper-v5", "td3", "td3", "none", 1, 1000, 50, [0.0] * 18 + [9000.0, 9000.0])
    minmax_after, _, _ = report.normalised_finals(report.scan(root), "minmax")
    assert not np.array_equal(minmax_before[("Hopper-v5", "darc", "none")], minmax_after[("Hopper-v5", "darc", "none")])


def test_difference_interval_by_hand():
    from coopac import stats

    assert stats.bootstrap_difference([1.0, 1.0, 1.0], [0.0, 0.0, 0.0]) == (1.0, 1.0, 1.0)
    # x = 0, 0, 3: a resampled mean is k (k threes of 3 draws, k ~ Binomial(3, 1/3)); P(k = 0) = 8/27 > 2.5%
    # and P(k = 3) = 1/27 > 2.5%, so the 95% interval is [0, 3] - 0 = [0, 3]; the difference is 1
    d, lo, hi = stats.bootstrap_difference([0.0, 0.0, 3.0], [0.0, 0.0, 0.0], reps=20000)
    assert (d, lo, hi) == (1.0, 0.0, 3.0)
    # y resampled too: x = 5, 5, 5 against y = 0, 0, 3 -> 5 - [0, 3] = [2, 5]
    assert stats.bootstrap_difference([5.0] * 3, [0.0, 0.0, 3.0], reps=20000) == (4.0, 2.0, 5.0)


def test_bold_follows_the_interval(tmp_path):
    root = str(tmp_path / "runs")
    three_seed_runs(root, env="Hopper-v5", base=(10.0, 20.0, 30.0), coop=(40.0, 50.0, 60.0))  # clearly above
    three_seed_runs(root, env="Walker2d-v5", base=(10.0, 20.0, 30.0), coop=(0.0, 25.0, 50.0))  # above, not clearly
    rows, envs = report.table(report.scan(root), ("none", "I", "II"), "none", reps=2000)
    better, diffs = rows[1].better, rows[1].diffs
    assert better == {"Hopper-v5": True, "Walker2d-v5": False}
    assert diffs["Hopper-v5"].lo > 0 and diffs["Walker2d-v5"].lo < 0 < diffs["Walker2d-v5"].diff
    rows, _ = report.table(report.scan(root), ("none", "I", "II"), "none", bold="mean")
    assert rows[1].better == {"Hopper-v5": True, "Walker2d-v5": True}
    written = report.make_report(root, str(tmp_path / "rep"), reps=500)
    md = open(written["table1.md"]).read()
    assert "interval of the difference to the base method lies above 0" in md
    assert "**50.00 ± 8.16**" in md and "**25.00" not in md and "P(X>Y) 1.00" in md
    csv_text = open(written["table1.csv"]).read()
    assert "diff_ci_low" in csv_text and "poi" in csv_text
    assert "+30.0 [" in open(written["table1.tex"]).read()


def test_report_lists_what_it_skipped(tmp_path):
    root = str(tmp_path / "runs")
    three_seed_runs(root)
    d = write_run(root, "Hopper-v5", "td3", "td3", "none", 0, 1000, 50, [1.0] * 20)
    with open(os.path.join(d, "metrics.csv"), "a") as f:
        f.write("garbage,row,here\n")
    bad = write_run(root, "Hopper-v5", "td3-I", "td3", "I", 0, 1000, 50, [1.0] * 19 + [float("nan")])
    empty = write_run(root, "Hopper-v5", "sd3", "sd3", "none", 0, 1000, 50, [])
    os.remove(os.path.join(empty, "metrics.csv"))
    written = report.make_report(root, str(tmp_path / "rep"), reps=100)
    text = open(written["report.md"]).read()
    skipped = text.split("**Skipped**")[1]
    assert "1 row(s) ignored (line 22: unreadable)" in skipped and "non-finite return_mean at step 1000" in skipped
    assert os.path.join(bad, "metrics.csv") in skipped and "missing" in skipped
    assert "nan" not in open(written["table1.md"]).read().lower()
    # what the pages print of a run is names: markup in a config.json's env, method or variant leaves it out
    for env, label, algo, coop in (
        ("Hopper-v5", "x", "<img src=x onerror=alert(1)>", "none"),
        ("Hopper-v5", "y", "td3", "I|II"),
        ("Hopper<b>-v5", "z", "td3", "none"),
    ):
        d = write_run(root, "Hopper-v5", label, algo, coop, 0, 1000, 50, [5.0] * 20)
        record = json.load(open(os.path.join(d, "config.json")))
        record["config"]["env"] = env
        json.dump(record, open(os.path.join(d, "config.json"), "w"))
    # and a value it records is printed without its markup: a method argument, a segment's CPU kind
    d = write_run(root, "Hopper-v5", "td3-hostile", "td3", "none", 0, 1000, 50, [5.0] * 20, method_args={"x": "<b>"})
    with open(os.path.join(d, "segments.jsonl"), "w") as f:
        f.write(json.dumps({"first_step": 0, "versions": {"cpu": "<i>k</i>"}}) + "\n")
    written = report.make_report(root, str(tmp_path / "rep2"), reps=100)
    names = ("table1.md", "table1.tex", "seeds.md", "summary.md", "provenance.md", "report.md")
    pages = "".join(open(written[name]).read() for name in names)
    assert "<" not in pages and not re.search(r"(?<!\\)\|II", pages)  # | escaped: no table cell broken
    assert "TD3 [args x=?b?]" in pages and "&lt;i&gt;k&lt;/i&gt; (1)" in open(written["provenance.md"]).read()
    skipped = open(written["report.md"]).read().split("**Skipped**")[1]
    assert skipped.count("is not a name; run left out") == 3


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--reps", "0"], "--reps must be a positive integer"),
        (["--min-seeds", "0"], "--min-seeds must be a positive integer"),
        (["--normalise", "zscore"], "unknown --normalise"),
        (["--bold", "always"], "unknown --bold"),
    ],
)
def test_report_flags_are_validated(tmp_path, capsys, argv, message):
    from coopac.cli import main

    root = str(tmp_path / "runs")
    three_seed_runs(root)
    assert main(["report", root, "--out", str(tmp_path / "rep"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not os.path.exists(tmp_path / "rep")


def test_a_variant_keeps_its_colour_in_every_panel(tmp_path, monkeypatch):
    """Hopper has only DARC and Our DARC (II), HalfCheetah DARC, I and II: each keeps one colour."""
    import matplotlib.figure

    root = str(tmp_path / "runs")
    for seed in (0, 1):
        write_run(root, "HalfCheetah-v5", "darc", "darc", "none", seed, 100, 50, [1.0, 2.0])
        write_run(root, "HalfCheetah-v5", "darc-I", "darc", "I", seed, 100, 50, [3.0, 4.0])
        write_run(root, "HalfCheetah-v5", "darc-II", "darc", "II", seed, 100, 50, [3.0, 5.0])
        write_run(root, "Hopper-v5", "darc", "darc", "none", seed, 100, 50, [5.0, 6.0])
        write_run(root, "Hopper-v5", "darc-II", "darc", "II", seed, 100, 50, [5.0, 7.0])
    saved = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: saved.append(fig))
    assert report.learning_curves(report.scan(root), str(tmp_path / "c.png"), "darc")
    cheetah, hopper = saved[0].axes
    colour = {line.get_label().rsplit(" (", 1)[0]: line.get_color() for line in cheetah.get_lines()}
    assert len(set(colour.values())) == 3
    assert {line.get_label().rsplit(" (", 1)[0]: line.get_color() for line in hopper.get_lines()} == {
        "DARC": colour["DARC"],
        "Our DARC (II)": colour["Our DARC (II)"],
    }


def test_runs_of_different_configurations_are_never_pooled(tmp_path):
    """Two TD3 experiments (different nets and batch) under one root: two labelled rows, never one pooled
    cell; each coop variant is compared only with the base run the same way."""
    root = str(tmp_path / "runs")
    pre = [0.0] * 18
    paper = {"hidden": [400, 300], "batch_size": 100}
    ours = {"hidden": [256, 256], "batch_size": 256}
    for seed in range(3):
        write_run(root, "HalfCheetah-v5", "a/td3", "td3", "none", seed, 1000, 50, pre + [10.0, 10.0 + seed], **paper)
        write_run(root, "HalfCheetah-v5", "b/td3", "td3", "none", seed, 1000, 50, pre + [100.0, 100.0 + seed], **ours)
        write_run(root, "HalfCheetah-v5", "b/td3-I", "td3", "I", seed, 1000, 50, pre + [130.0, 130.0 + seed], **ours)
    rows, _ = report.table(report.scan(root), ("none", "I", "II"), "none", min_seeds=3, reps=200)
    by_name = {r.name: r for r in rows}
    assert sorted(by_name) == [
        "Our TD3 (I) [batch 256, hidden 256-256]",
        "TD3 [batch 100, hidden 400-300]",
        "TD3 [batch 256, hidden 256-256]",
    ]
    assert by_name["TD3 [batch 100, hidden 400-300]"].cells["HalfCheetah-v5"].mean == pytest.approx(
        10.5
    )  # (6 x 10 + 0 + 1 + 2) / 6
    assert by_name["TD3 [batch 256, hidden 256-256]"].cells["HalfCheetah-v5"].seeds == 3
    d = by_name["Our TD3 (I) [batch 256, hidden 256-256]"].diffs["HalfCheetah-v5"]
    assert d.diff == pytest.approx(30.0) and (d.seeds, d.base_seeds) == (3, 3)  # against its own base only
    # budgets: a 300-step and a 1000-step run of one method are two rows too
    root2 = str(tmp_path / "runs2")
    write_run(root2, "Hopper-v5", "short", "td3", "none", 0, 300, 50, [1.0] * 6)
    write_run(root2, "Hopper-v5", "long", "td3", "none", 0, 1000, 50, [2.0] * 20)
    names = [r.name for r in report.table(report.scan(root2), ("none", "I", "II"), "none")[0]]
    assert names == ["TD3 [steps 1000]", "TD3 [steps 300]"]
    # a variant without a base run the same way gets no difference
    root3 = str(tmp_path / "runs3")
    for seed in range(3):
        write_run(root3, "Hopper-v5", "td3", "td3", "none", seed, 1000, 50, pre + [1.0, 1.0], batch_size=100)
        write_run(root3, "Hopper-v5", "td3-I", "td3", "I", seed, 1000, 50, pre + [5.0, 5.0], batch_size=256)
    rows, _ = report.table(report.scan(root3), ("none", "I", "II"), "none", min_seeds=3, reps=200)
    assert [(r.name, r.diffs) for r in rows] == [("TD3 [batch 100]", {}), ("Our TD3 (I) [batch 256]", {})]


def test_a_default_spelled_out_is_the_same_experiment(tmp_path):
    """--actor-delay 2 is TD3's default and lambda=0.1 DARC's HalfCheetah value: one cell each, no label;
    a value that really differs (lambda 0.3, actor delay 3) is its own labelled row."""
    root = str(tmp_path / "runs")
    env = "HalfCheetah-v5"
    write_run(root, env, "a/td3", "td3", "none", 0, 1000, 50, [1.0] * 20, actor_delay=None)
    write_run(root, env, "b/td3", "td3", "none", 1, 1000, 50, [3.0] * 20, actor_delay=2)
    write_run(root, env, "c/td3", "td3", "none", 2, 1000, 50, [9.0] * 20, actor_delay=3)
    write_run(root, env, "a/darc", "darc", "none", 0, 1000, 50, [1.0] * 20, method_args={})
    write_run(root, env, "b/darc", "darc", "none", 1, 1000, 50, [3.0] * 20, method_args={"lambda": 0.1})
    write_run(root, env, "c/darc", "darc", "none", 2, 1000, 50, [9.0] * 20, method_args={"lambda": 0.3})
    rows, _ = report.table(report.scan(root), ("none", "I", "II"), "none")
    cells = {r.name: (r.cells[env].seeds, r.cells[env].mean) for r in rows}
    assert cells == {
        "TD3 [actor delay default]": (2, 2.0),
        "TD3 [actor delay 3]": (1, 9.0),
        "DARC [args default]": (2, 2.0),
        "DARC [args lambda=0.3]": (1, 9.0),
    }


def test_seeds_still_going_are_not_compared(tmp_path):
    """A seed at 40% of its budget is not a final return: a cell with finished seeds reports those and counts
    the running ones apart, a cell of running seeds only is marked *, and neither enters a difference or the
    aggregates."""
    root = str(tmp_path / "runs")
    env, pre = "Hopper-v5", [0.0] * 18
    for seed in range(3):
        write_run(root, env, "td3", "td3", "none", seed, 1000, 50, pre + [10.0, 10.0])
        write_run(root, env, "td3-I", "td3", "I", seed, 1000, 50, pre + [16.0, 16.0])
    write_run(root, env, "td3-I", "td3", "I", 3, 1000, 50, [100.0] * 8, done=False)  # at 400 of 1000
    for seed in range(2):
        write_run(root, env, "td3-II", "td3", "II", seed, 1000, 50, [100.0] * 8, done=False)
    runs = report.scan(root)
    rows, _ = report.table(runs, ("none", "I", "II"), "none", min_seeds=3, reps=200)
    by_name = {r.name: r for r in rows}
    one, two = by_name["Our TD3 (I)"], by_name["Our TD3 (II)"]
    c1, c2 = one.cells[env], two.cells[env]
    assert (c1.seeds, c1.going, c1.partial, c1.mean) == (3, 1, False, 16.0)  # the 100.0s of seed 3 left out
    assert c1.text() == "16.00 ± 0.00 (+1 going)"
    assert (c2.seeds, c2.going, c2.partial, c2.mean) == (2, 0, True, 100.0) and c2.text() == "100.00 ± 0.00*"
    d = one.diffs[env]
    assert d.diff == pytest.approx(6.0) and (d.seeds, d.base_seeds) == (3, 3) and d.running == (1, 0)
    assert "1 seed(s) still going left out" in d.text()
    assert two.diffs[env].text() == "not compared: 2 seed(s) still going left out" and not two.better[env]
    agg = report.aggregates(runs, reps=100, min_seeds=3)
    assert set(agg["iqm"]) == {"none", "I"}  # II has no finished seed
    norm, _, _ = report.normalised_finals(runs, "none")
    assert norm[("Hopper-v5", "td3", "I")] == pytest.approx([16.0, 16.0, 16.0])  # the running seed left out
    csv_text = report.table_csv(rows)
    assert ",nan," not in csv_text
    by_row = {(r["method"], r["env"]): r for r in csv.DictReader(io.StringIO(csv_text))}
    first, second = by_row[("Our TD3 (I)", env)], by_row[("Our TD3 (II)", env)]
    assert (first["seeds"], first["going"], first["partial"]) == ("3", "1", "0")  # seed 3 counted apart
    assert (second["seeds"], second["going"], second["partial"]) == ("2", "0", "1")


def test_output_paths_seeds_and_batching_do_not_split_a_cell(tmp_path):
    root = str(tmp_path / "runs")
    for seed, batching in ((0, "loop"), (1, "threads")):
        write_run(
            root,
            "Hopper-v5",
            f"x{seed}/td3",
            "td3",
            "none",
            seed,
            1000,
            50,
            [1.0] * 20,
            seed_batching=batching,
            checkpoint_every=seed * 100,
        )
    rows, _ = report.table(report.scan(root), ("none", "I", "II"), "none")
    assert [(r.name, r.cells["Hopper-v5"].seeds) for r in rows] == [("TD3", 2)]


def test_same_configuration_and_seed_twice_is_one_seed(tmp_path):
    root = str(tmp_path / "runs")
    for copy in ("a", "b", "c"):
        write_run(root, "Hopper-v5", f"{copy}/td3", "td3", "none", 0, 1000, 50, [1.0] * 20)
    skipped = []
    runs = report.scan(root, skipped)
    assert len(runs) == 1 and runs[0].path.endswith(os.path.join("a", "td3", "seed0"))
    assert [reason.split(" (")[0] for _, reason in skipped] == [f"duplicate of {runs[0].path}"] * 2


def test_of_two_copies_of_a_seed_the_finished_then_the_longer_counts(tmp_path):
    """A killed copy first in path order must not hide the finished one."""
    root = str(tmp_path / "runs")
    write_run(root, "Hopper-v5", "a/td3", "td3", "none", 0, 1000, 50, [1.0] * 8, done=False)  # killed at 400
    write_run(root, "Hopper-v5", "b/td3", "td3", "none", 0, 1000, 50, [2.0] * 20)  # finished
    write_run(root, "Hopper-v5", "c/td3", "td3", "none", 0, 1000, 50, [3.0] * 12, done=False)  # longer, going
    skipped = []
    (run,) = report.scan(root, skipped)
    assert run.path.endswith(os.path.join("b", "td3", "seed0")) and run.final == 2.0
    assert sorted(p.split(os.sep)[-3] for p, _ in skipped) == ["a", "c"]
    shutil.rmtree(os.path.join(root, "Hopper-v5", "b"))  # none finished: the longer
    (run,) = report.scan(root)
    assert run.path.endswith(os.path.join("c", "td3", "seed0"))


def test_rows_off_the_evaluation_grid_are_skipped(tmp_path):
    root = str(tmp_path / "runs")
    d = write_run(root, "Hopper-v5", "td3", "td3", "none", 0, 1000, 50, [7.0] * 20)
    with open(os.path.join(d, "metrics.csv"), "a") as f:
        f.write("1,2,3\n")  # not an evaluation of this run
        f.write("1000,2,3\n")  # a second row for the last step
    skipped = []
    (run,) = report.scan(root, skipped)
    assert run.final == 7.0 and not run.partial and len(run.evals) == 20
    assert "2 row(s) ignored" in skipped[0][1] and "step 1 is not on the run's evaluation grid" in skipped[0][1]
    assert "step 1000 does not follow step 1000" in skipped[0][1]


def test_a_finished_run_without_metrics_is_damaged(tmp_path):
    root = str(tmp_path / "runs")
    d = write_run(root, "Hopper-v5", "td3", "td3", "none", 0, 1000, 50, [1.0] * 20)
    os.remove(os.path.join(d, "metrics.csv"))
    skipped = []
    assert report.scan(root, skipped) == [] and "damaged" in skipped[0][1]


def test_profile_range_is_where_the_scores_are_and_holds_the_base():
    taus = report.profile_taus({"none": np.array([[0.9, 1.1]]), "I": np.array([[1.6, 2.0]])})
    assert (taus[0], taus[-1]) == pytest.approx((0.9 - 0.055, 2.0 + 0.055))  # the scores' range, 5% of it either side
    taus = report.profile_taus({"none": np.array([[1.02, 1.05]])})  # above the base's 1: widened to hold it
    assert (taus[0], taus[-1]) == pytest.approx((1.0 - 0.05 * 0.05, 1.05 + 0.05 * 0.05))
    taus = report.profile_taus({"none": np.array([[10.0, 20.0]])}, anchor=None)  # raw returns: no anchor
    assert (taus[0], taus[-1]) == pytest.approx((9.5, 20.5))


def _cell(root, env, coop, finals, steps=1000, eval_every=50, algo="darc"):
    """Seeds whose final window (the last 100 steps: two evaluations) averages ``finals[seed]``."""
    label = algo if coop == "none" else f"{algo}-{coop}"
    for seed, final in enumerate(finals):
        write_run(
            root, env, label, algo, coop, seed, steps, eval_every, [0.0] * (steps // eval_every - 2) + [final] * 2
        )


def test_report_writes_welch_holm_and_readings(tmp_path):
    """Two comparisons form the family: Welch's p by scipy, Holm's adjustment by hand, the readings
    generated from them; --interval bootstrap keeps the same p and changes only the interval."""
    from scipy import stats as st

    from coopac import stats

    root = str(tmp_path / "runs")
    base, up, same = [10.0, 11.0, 12.0, 13.0, 14.0], [20.0, 21.0, 22.0, 23.0, 24.0], [10.5, 11.0, 12.5, 13.0, 13.0]
    _cell(root, "HalfCheetah-v5", "none", base)
    _cell(root, "HalfCheetah-v5", "I", up)
    _cell(root, "HalfCheetah-v5", "II", same)
    written = report.make_report(root, str(tmp_path / "out"), reps=200, normalise="none")
    p_up, p_same = (st.ttest_ind(v, base, equal_var=False).pvalue for v in (up, same))
    holm = [min(1.0, 2 * min(p_up, p_same)), max(min(1.0, 2 * min(p_up, p_same)), max(p_up, p_same))]
    rows = list(csv.DictReader(open(written["table1.csv"])))
    by = {r["coop"]: r for r in rows}
    assert float(by["I"]["p_welch"]) == pytest.approx(p_up) and float(by["II"]["p_welch"]) == pytest.approx(p_same)
    assert float(by["I"]["p_holm"]) == pytest.approx(holm[0]) and float(by["II"]["p_holm"]) == pytest.approx(holm[1])
    assert by["I"]["interval"] == "welch" and by["I"]["bold"] == "1" and by["II"]["bold"] == "0"
    ci = st.ttest_ind(up, base, equal_var=False).confidence_interval()
    assert (float(by["I"]["diff_ci_low"]), float(by["I"]["diff_ci_high"])) == pytest.approx(tuple(ci))
    assert by["I"]["paper_claim"] == ""  # 1000 steps: not the paper's budget, no claim to test
    need = stats.seeds_needed(10.0, np.std(up, ddof=1), np.std(base, ddof=1))
    assert int(by["I"]["seeds_needed_observed"]) == need
    readings = open(written["readings.md"]).read()
    assert "of which 1 survive(s) at 5%" in readings and "2 tested comparison(s)" in readings
    assert "- Our DARC (I), HalfCheetah-v5: improvement: interval above 0 (Holm: survives): +10.0 [" in readings
    assert "- Our DARC (II), HalfCheetah-v5: no difference established: " in readings
    assert readings in open(written["report.md"]).read()
    boot = report.make_report(root, str(tmp_path / "boot"), reps=200, normalise="none", interval="bootstrap")
    brow = {r["coop"]: r for r in csv.DictReader(open(boot["table1.csv"]))}
    assert brow["I"]["interval"] == "bootstrap" and brow["I"]["p_welch"] == by["I"]["p_welch"]
    lo, hi = stats.bootstrap_difference(up, base, reps=200)[1:]
    assert (float(brow["I"]["diff_ci_low"]), float(brow["I"]["diff_ci_high"])) == (lo, hi)
    assert "95% bootstrap interval" in open(boot["table1.md"]).read()


def test_a_1m_cell_is_tested_against_the_papers_claim(tmp_path):
    """At the paper's budget the reading says whether its claimed difference (Our SW (II) minus SW on
    HalfCheetah, Table 1) lies inside the interval, and how many seeds would detect it."""
    from coopac import paper, stats

    root = str(tmp_path / "runs")
    claim = paper.TABLE1[("sw", "II")]["HalfCheetah"][0] - paper.TABLE1[("sw", "none")]["HalfCheetah"][0]
    base = [11000.0, 11500.0, 10500.0, 11200.0, 10800.0]
    _cell(root, "HalfCheetah-v5", "none", base, steps=1_000_000, eval_every=100_000, algo="sw")
    _cell(root, "HalfCheetah-v5", "II", [b + 100 for b in base], steps=1_000_000, eval_every=100_000, algo="sw")
    written = report.make_report(root, str(tmp_path / "out"), reps=200, normalise="none")
    row = next(r for r in csv.DictReader(open(written["table1.csv"])) if r["coop"] == "II")
    assert float(row["paper_claim"]) == pytest.approx(claim, abs=0.01)
    sd = np.std(base, ddof=1)
    assert int(row["seeds_needed_claimed"]) == stats.seeds_needed(round(claim, 2), sd, sd)
    line = open(written["readings.md"]).read().splitlines()[-1]
    # +100 with sd 383 over 5 seeds: an interval about +-560 wide holds 0 but not the claimed +1040
    assert line.startswith("- Our SW (II), HalfCheetah-v5: no difference established: +100.0 [")
    assert f"rules out the paper's claim ({claim:+.1f})" in line


def test_a_replaced_seed_is_marked_with_both_window_means(tmp_path):
    """collect replaced a seed's rows by a rerun from zero that differed: the report marks the seed and
    gives the replaced and the new means over the final window of the steps both hold."""
    from coopac import reproduce

    root = str(tmp_path / "runs")
    _cell(root, "HalfCheetah-v5", "none", [1.0, 2.0, 3.0])
    seed1 = os.path.join(root, "HalfCheetah-v5", "darc", "seed1")
    old = write_run(
        str(tmp_path / "old"), "HalfCheetah-v5", "darc", "darc", "none", 1, 1000, 50, [5.0] * 10, done=False
    )
    reproduce.record_replacement(old, seed1)  # what collect writes when it replaces old's rows by seed1's
    os.replace(os.path.join(old, "replaced.json"), os.path.join(seed1, "replaced.json"))
    written = report.make_report(root, str(tmp_path / "out"), reps=50, normalise="none")
    seeds = open(written["seeds.md"]).read()
    assert "| DARC | HalfCheetah-v5 | 1.0 | 2.0† | 3.0 |" in seeds
    # the steps both hold are 50..500: their final window (the last 50 steps) is the evaluation at 500, where
    # the replaced run had 5.0 and the new one 0.0
    assert (
        "- DARC, HalfCheetah-v5, seed 1: 10 evaluation(s), first differing at step 50; mean evaluation over "
        "(450, 500], the final window of the steps both hold: 5.0 replaced, 0.0 now."
    ) in seeds


def test_report_never_writes_into_a_run_directory(runs, tmp_path, capsys):
    from coopac.cli import main

    seed = os.path.join(runs, "Hopper-v5", "darc", "seed0")
    before = sorted(os.listdir(seed))
    for out in (seed, os.path.join(seed, "report"), os.path.join(seed, "deep", "er")):
        assert main(["report", runs, "--out", out]) == 2
        assert f"is inside the run directory {os.path.realpath(seed)}" in capsys.readouterr().err
    assert sorted(os.listdir(seed)) == before


def test_a_report_that_fails_writes_none_of_its_files(runs, tmp_path, monkeypatch, capsys):
    """A failure part way (here the curves' figure: a full disk) leaves --out as it was, byte for byte (the
    last report's files, nothing new, no temporary); the next report writes every file."""
    from coopac.cli import main
    from coopac.report import figures

    out = tmp_path / "rep"
    out.mkdir()
    (out / "table1.md").write_text("the last report's table\n")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report, "learning_curves", full_disk)
    assert main(["report", runs, "--out", str(out), "--reps", "50"]) == 4
    assert "coopac: storage error: cannot write the report to " in capsys.readouterr().err
    assert os.listdir(out) == ["table1.md"] and (out / "table1.md").read_text() == "the last report's table\n"
    monkeypatch.setattr(report, "learning_curves", figures.learning_curves)
    written = report.make_report(runs, str(out), reps=50)
    assert sorted(os.listdir(out)) == sorted(written) and "report.md" in written and "curves_darc.png" in written


def test_report_reads_a_plugins_runs_only_with_the_plugin_imported(tmp_path, monkeypatch):
    """A run of a plugin's env records its module; the report imports no module a run names (importing runs
    its code): such runs are left out, saying which --import they need; with it, --normalise base makes the
    plugin's env for its random-policy return."""
    marker = tmp_path / "imported"
    (tmp_path / "report_env_plugin.py").write_text(
        "import pathlib, gymnasium as gym\n"
        f"pathlib.Path({str(marker)!r}).touch()\n"
        "gym.register('coopac-test/ReportPendulum-v0', entry_point="
        "'gymnasium.envs.classic_control.pendulum:PendulumEnv', max_episode_steps=10)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "report_env_plugin", raising=False)  # imported fresh below, forgotten after
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    root = str(tmp_path / "runs")
    env = "coopac-test/ReportPendulum-v0"
    for coop, finals in (("none", [-100.0, -110.0, -120.0]), ("I", [-90.0, -95.0, -100.0])):
        label = "td3" if coop == "none" else "td3-I"
        for seed, final in enumerate(finals):
            write_run(
                root, env, label, "td3", coop, seed, 1000, 50, [0.0] * 18 + [final] * 2, imports=["report_env_plugin"]
            )
    write_run(root, "Pendulum-v1", "td3", "td3", "none", 0, 1000, 50, [-150.0] * 20)  # needs no plugin
    written = report.make_report(root, str(tmp_path / "plain"), reps=50)
    assert not marker.exists()
    skipped = open(written["report.md"]).read()
    assert skipped.count("was made with --import report_env_plugin: coopac imports no module a file names") == 6
    assert "Pendulum-v1" in open(written["seeds.csv"]).read() and env not in open(written["seeds.csv"]).read()
    write_run(root, "Pendulum-v1", "td3", "td3", "none", 1, 1000, 50, [-150.0] * 20, imports=[["not", "a", "name"]])
    written = report.make_report(os.path.join(root, "Pendulum-v1"), str(tmp_path / "bad"), reps=50)
    assert (
        "names its plugin modules as [['not', 'a', 'name']], not as a list of module names"
        in open(written["report.md"]).read()
    )
    shutil.rmtree(os.path.join(root, "Pendulum-v1"))
    written = report.make_report(root, str(tmp_path / "out"), reps=50, imports=["report_env_plugin"])
    assert marker.exists()
    aggregates = open(written["aggregates.md"]).read()
    assert f"{env} td3: " in aggregates  # its reference: the plugin env's random return -> the base's mean
