"""The report on synthetic run directories with known metrics: numbers by hand and by rliable directly."""
import json
import math
import os

import numpy as np
import pytest

from coopac import report

HEADER = "step,return_mean,return_std\n"


def write_run(root, env, label, algo, coop, seed, steps, eval_every, returns, done=True):
    d = os.path.join(root, env, label, f"seed{seed}")
    os.makedirs(d)
    cfg = {"env": env, "algo": algo, "coop": coop, "pairs": None, "steps": steps, "eval_every": eval_every}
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
    rows, envs = report._table(report.scan(runs), ("none", "I", "II"), "none")
    assert envs == ["HalfCheetah-v5", "Hopper-v5"]
    cells = {(name, env): c for name, _, _, cs, _ in rows for env, c in cs.items()}
    base = cells[("DARC", "HalfCheetah-v5")]
    assert base.mean == pytest.approx(25.0)
    assert base.std == pytest.approx(math.sqrt((15**2 + 5**2 + 5**2 + 15**2) / 4))  # pooled, population std
    assert base.seed_std == pytest.approx(10.0)  # finals 15 and 35
    assert cells[("Our DARC (I)", "HalfCheetah-v5")].mean == pytest.approx(57.5)
    better = {(name): b for name, _, _, _, b in rows}
    assert better["Our DARC (I)"] == {"HalfCheetah-v5": True, "Hopper-v5": False}  # 3 < 4 on Hopper


def test_markdown_latex_csv_and_figures(runs, tmp_path):
    out = str(tmp_path / "rep")
    written = report.make_report(runs, out, reps=200)
    md = open(written["table1.md"]).read()
    assert "| DARC | 25.00 ± 11.18 | 4.00 ± 2.24 |" in md
    assert "**57.50 ± 8.29**" in md and "budget 1,000" in md and "last 10% of the budget" in md
    assert "\\textbf{57.50 $\\pm$ 8.29}" in open(written["table1.tex"]).read()
    assert "std_over_seed_finals" in open(written["table1.csv"]).read()
    for name in ("curves_darc.png", "profiles.png", "report.md"):
        assert os.path.getsize(written[name]) > 1000 or name == "report.md"


def test_iqm_and_probability_of_improvement_match_rliable_and_hand(runs):
    from rliable import metrics

    agg = report.aggregates(report.scan(runs), reps=500)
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


def test_coop_runs_without_their_base_method_report_without_comparison(tmp_path):
    root = str(tmp_path / "runs")
    write_run(root, "Hopper-v5", "sd3-II", "sd3", "II", 0, 1000, 50, [0.0] * 18 + [3.0, 5.0])
    write_run(root, "Hopper-v5", "gd3-II", "gd3", "II", 0, 1000, 50, [0.0] * 18 + [1.0, 1.0])
    agg = report.aggregates(report.scan(root), reps=100)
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
    assert "| TD3 | 3.00 ± 0.00* |" in md and "still going" in md


def test_paper_numbers_beside_ours_at_one_million(tmp_path):
    root = str(tmp_path / "runs")
    write_run(root, "Hopper-v5", "darc", "darc", "none", 0, 1_000_000, 100_000, [float(i) for i in range(10)])
    md = open(report.make_report(root, str(tmp_path / "rep"), reps=100)["table1.md"]).read()
    assert "3430.68 ± 304.60" in md and "-v2" in md


def test_report_on_nothing_is_a_clear_error(tmp_path, capsys):
    from coopac.cli import main

    assert main(["report", str(tmp_path)]) == 2
    assert "no run directories" in capsys.readouterr().err
