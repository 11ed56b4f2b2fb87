"""The report's statistics, against hand computation, scipy and textbook values: Welch's interval and p,
Holm's adjustment, the power of a Welch test and the seeds it needs, and the readings built on them."""

import numpy as np
import pytest
from scipy import stats as st

from coopac import stats
from coopac.errors import UserError
from coopac.report.tables import Difference

X, Y = [1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 2.5, 3.5, 6.0, 7.0]


def test_welch_interval_and_p_by_hand_and_against_scipy():
    c = stats.welch_difference(X, Y)
    # by hand: means 3 and 4.2; sample variances 2.5 and 19.3 / 4 = 4.825; se^2 = 0.5 + 0.965 = 1.465;
    # Welch-Satterthwaite df = 1.465^2 / (0.5^2 / 4 + 0.965^2 / 4) = 2.146225 / 0.29530625
    assert c.diff == pytest.approx(-1.2) and c.df == pytest.approx(2.146225 / 0.29530625)
    half = st.t.ppf(0.975, 2.146225 / 0.29530625) * np.sqrt(1.465)
    assert (c.lo, c.hi) == pytest.approx((-1.2 - half, -1.2 + half))
    assert c.p == pytest.approx(2 * st.t.sf(1.2 / np.sqrt(1.465), 2.146225 / 0.29530625))
    ref = st.ttest_ind(X, Y, equal_var=False)
    assert c.p == pytest.approx(ref.pvalue, rel=1e-12)
    assert (c.lo, c.hi) == pytest.approx(tuple(ref.confidence_interval()), rel=1e-12)
    assert c.method == "welch" and c.p == pytest.approx(0.35333, abs=1e-5)


def test_welch_edge_cases():
    same = stats.welch_difference([2.0, 2.0], [1.0, 1.0])  # no spread: the interval is the point
    assert (same.diff, same.lo, same.hi, same.p) == (1.0, 1.0, 1.0, 0.0)
    assert stats.welch_difference([1.0, 1.0], [1.0, 1.0]).p == 1.0
    with pytest.raises(ValueError, match="at least two"):
        stats.welch_difference([1.0], [1.0, 2.0])


def test_compare_picks_the_interval_and_keeps_welchs_p():
    boot = stats.compare(X, Y, "bootstrap", reps=5000)
    assert boot.method == "bootstrap" and boot.p == stats.welch_difference(X, Y).p
    assert (boot.diff, boot.lo, boot.hi) == stats.bootstrap_difference(X, Y, reps=5000)
    # the percentile bootstrap is narrower than Welch's at n = 5: why it is not the default
    welch = stats.compare(X, Y)
    assert boot.hi - boot.lo < welch.hi - welch.lo
    with pytest.raises(UserError, match="--interval"):
        stats.compare(X, Y, "bca")


def test_holm_adjustment_worked_example():
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> max so far 0.06
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert stats.holm([0.02]) == [0.02] and stats.holm([]) == []


def test_power_and_seeds_needed_match_cohens_table():
    # two-sided 5%, 80% power, equal n and sd (Welch's df is then the pooled 2n - 2): Cohen's d = 1, 0.8,
    # 0.5 need 17, 26, 64 per group; n = 17 at d = 1 has power 0.807 (G*Power), 16 has 0.781
    assert stats.welch_power(1.0, 1.0, 1.0, 17) == pytest.approx(0.8070, abs=1e-4)
    assert stats.welch_power(1.0, 1.0, 1.0, 16) == pytest.approx(0.7814, abs=1e-4)
    assert [stats.seeds_needed(d, 1.0, 1.0) for d in (1.0, 0.8, 0.5)] == [17, 26, 64]
    assert stats.seeds_needed(-1.0, 1.0, 1.0) == 17  # the sign does not matter (two-sided)
    assert stats.seeds_needed(2.0, 10.0, 1.0) > stats.seeds_needed(2.0, 1.0, 1.0)  # more spread, more seeds
    assert stats.seeds_needed(0.0, 1.0, 1.0) is None and stats.seeds_needed(1e-6, 1.0, 1.0) is None


def _difference(x, y, claim=None):
    c = stats.compare(x, y)
    d = Difference(c.diff, c.lo, c.hi, len(x), len(y), p=c.p, sds=(np.std(x, ddof=1), np.std(y, ddof=1)))
    d.claim = claim
    return d


def test_readings_use_the_fixed_vocabulary():
    up = _difference([10.0, 11.0, 12.0, 11.0, 10.5], [1.0, 2.0, 3.0, 2.0, 1.5], claim=50.0)
    up.p_holm = stats.holm([up.p, 0.5])[0]
    assert up.verdict() == "improvement: interval above 0 (Holm: survives)"
    assert up.claim_text() == "rules out the paper's claim (+50.0)"
    assert up.reading().startswith("improvement: interval above 0 (Holm: survives): +9.0 [")
    down = _difference([1.0, 2.0, 3.0, 2.0, 1.5], [10.0, 11.0, 12.0, 11.0, 10.5])
    down.p_holm = 0.2
    assert down.verdict() == "lower than base: interval below 0 (Holm: does not survive)"
    flat = _difference(X, Y, claim=-1.0)
    assert flat.verdict() == "no difference established"
    assert flat.claim_text() == "consistent with the paper's claim (-1.0)"
    need = flat.seeds_needed()
    assert need == {"observed": stats.seeds_needed(-1.2, *flat.sds), "claimed": stats.seeds_needed(-1.0, *flat.sds)}
    assert f"{need['observed']} for the observed -1.2, {need['claimed']} for the claimed -1.0" in flat.reading()
    untested = Difference(3.0, None, None, 2, 1)
    assert untested.verdict() == "not tested" and untested.claim_text() == ""
