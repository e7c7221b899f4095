"""mavtrack/stats.py against tabulated Student-t values and a hand-worked Welch test."""

import math

import numpy as np
import pytest

from mavtrack.stats import describe, paired, t_cdf, t_ppf, welch


@pytest.mark.parametrize(
    ("df", "q975"),
    [(1, 12.7062), (2, 4.3027), (4, 2.7764), (8, 2.3060), (19, 2.0930), (39, 2.0227)],
)
def test_t_quantiles_match_the_table(df, q975):
    assert t_ppf(0.975, df) == pytest.approx(q975, abs=1e-4)
    assert t_cdf(q975, df) == pytest.approx(0.975, abs=1e-5)
    assert t_ppf(0.025, df) == pytest.approx(-q975, abs=1e-4)
    assert t_cdf(0.0, df) == 0.5


def test_sample_std_and_paired_ci():
    d = describe([1.0, 2.0, 3.0])
    assert d["n"] == 3 and d["std"] == pytest.approx(1.0) and d["se"] == pytest.approx(1 / 3**0.5)
    p = paired([3.0, 5.0, 4.0, 6.0], [1.0, 2.0, 3.0, 3.0])  # diffs 2, 3, 1, 3
    half = 3.1824 * np.std([2, 3, 1, 3], ddof=1) / 2
    assert p["mean"] == 2.25 and p["below"] == 0
    assert p["ci"] == pytest.approx((2.25 - half, 2.25 + half), abs=1e-3)
    assert paired([1.0], [0.0])["ci"] is None


def test_welch_matches_a_hand_computation():
    a, b = [19.0, 22, 16, 29, 24], [20.0, 11, 17, 12]
    va, vb = np.var(a, ddof=1) / 5, np.var(b, ddof=1) / 4
    t = (np.mean(a) - np.mean(b)) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 4 + vb**2 / 3)
    w = welch(a, b)
    assert w["t"] == pytest.approx(t) and w["df"] == pytest.approx(df)
    assert w["p"] == pytest.approx(2 * (1 - t_cdf(t, df)))
    assert 0.02 < w["p"] < 0.06  # df ~ 6.9, t ~ 2.6
    half = t_ppf(0.975, df) * math.sqrt(va + vb)
    assert w["ci"] == pytest.approx((w["diff"] - half, w["diff"] + half))
    assert (w["ci"][0] > 0) == (w["p"] < 0.05)  # the interval excludes 0 iff p < 0.05
    with pytest.raises(ValueError):
        welch([1.0], [2.0, 3.0])
