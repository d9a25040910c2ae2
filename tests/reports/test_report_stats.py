"""stats.py against hand-computed values (rliable's test style: tiny vectors, exact answers)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from report_helpers import t_84_df2

from roboaux_lab.reports import stats as st


def _t_df4(p: float) -> float:
    """t.ppf(p, 4) in closed form: a = 4p(1-p), t = ±2 sqrt(cos(arccos(sqrt a) / 3) / sqrt a - 1)."""
    a = 4 * p * (1 - p)
    return math.copysign(2 * math.sqrt(math.cos(math.acos(math.sqrt(a)) / 3) / math.sqrt(a) - 1), p - 0.5)


def test_t_quantile_matches_closed_forms() -> None:
    # df=1 is Cauchy: t_p = tan(pi (p - 1/2)); df=2: t_p = (2p-1)/sqrt(2p(1-p)); df=4 above
    assert st.t_ppf(0.975, 1) == pytest.approx(math.tan(math.pi * 0.475), rel=1e-10)
    assert st.t_ppf(0.84, 2) == pytest.approx(t_84_df2(), rel=1e-10)
    assert st.t_ppf(0.84, 2) == pytest.approx(1.3116, abs=5e-5)  # the thesis' band factor at n=3
    assert st.t_ppf(0.975, 4) == pytest.approx(2.7764, abs=5e-5)
    for q in (0.6, 0.84, 0.975):
        assert st.t_ppf(q, 4) == pytest.approx(_t_df4(q), rel=1e-10)
    assert st.t_ppf(0.975, 10) == pytest.approx(2.2281388519649385, rel=1e-9)
    assert st.t_ppf(0.16, 5) == pytest.approx(-st.t_ppf(0.84, 5))
    assert st.t_ppf(0.5, 7) == 0.0
    assert math.isnan(st.t_ppf(0.84, 0))  # one seed: no band, as scipy's t.ppf(0.84, 0) is NaN
    assert math.isnan(st.t_ppf(0.0, 3)) and math.isnan(st.t_ppf(1.0, 3))


def test_t_quantile_matches_printed_tables() -> None:
    # two-sided 95% critical values as printed in any t table (3 decimals)
    for df, value in ((3, 3.182), (5, 2.571), (9, 2.262), (30, 2.042)):
        assert st.t_ppf(0.975, df) == pytest.approx(value, abs=5e-4)


def test_bands_by_hand() -> None:
    v = np.array([1.0, 2.0, 5.0])  # mean 8/3, sd = sqrt(((5/3)^2 + (2/3)^2 + (7/3)^2) / 2) = sqrt(13/3)
    sd = math.sqrt(13 / 3)
    m, lo, hi = st.mean_band(v, "t68")
    assert m == pytest.approx(8 / 3)
    assert hi - m == pytest.approx(sd / math.sqrt(3) * t_84_df2())
    assert m - lo == pytest.approx(hi - m)
    assert st.mean_band(v, "std")[2] == pytest.approx(8 / 3 + sd)
    assert st.mean_band(v, "ci95")[2] == pytest.approx(8 / 3 + sd / math.sqrt(3) * 4.302652729911275)
    assert math.isnan(st.mean_band([4.0], "t68")[1])
    with pytest.raises(ValueError, match="unknown band"):
        st.band_halfwidth([1.0], [3], "sem")


def test_iqm_trims_a_quarter_each_side() -> None:
    assert st.iqm(np.arange(1.0, 9.0)) == 4.5  # drop 1, 2 and 7, 8: mean(3, 4, 5, 6)
    assert st.iqm(np.array([[1, 2], [2, 2], [1, 1], [2, 1]], dtype=float)) == 1.5  # rliable's metrics_test
    assert st.iqm([1.0, 2.0, 30.0]) == 11.0  # n < 4 trims nothing: the IQM is the mean
    assert st.aggregate_mean(np.array([[1.0, 10.0], [3.0, 30.0]])) == 11.0


def test_probability_of_improvement_counts_pairs_ties_half() -> None:
    # pairs x > y: 1 beats 0; 2 beats 0, 1.5 and ties 2; 3 beats all: (1 + 2.5 + 3) / 9
    assert st.probability_of_improvement([1.0, 2.0, 3.0], [0.0, 1.5, 2.0]) == pytest.approx(6.5 / 9)
    assert st.probability_of_improvement([5.0, 5.0], [5.0, 5.0]) == 0.5
    assert st.probability_of_improvement([0.0], [1.0]) == 0.0
    # two tasks: average of the per-task probabilities (1 and 1/4)
    assert st.probability_of_improvement([[2.0], [3.0]], [[1.0], [4.0, 5.0]]) == pytest.approx(0.5)


def test_bootstrap_is_reproducible_and_brackets_the_point() -> None:
    x = np.array([1.0, 2.0, 4.0, 8.0, 9.0])
    a = st.stratified_bootstrap_ci(x, "iqm", rng=np.random.default_rng(7), reps=500)
    b = st.stratified_bootstrap_ci(x, "iqm", rng=np.random.default_rng(7), reps=500)
    c = st.stratified_bootstrap_ci(x, "iqm", rng=np.random.default_rng(8), reps=500)
    assert a == b and a != c
    assert a[0] == st.iqm(x) and a[1] <= a[0] <= a[2]
    point, lo, hi = st.stratified_bootstrap_ci(
        [3.0, 3.0, 3.0], "mean", rng=np.random.default_rng(0), reps=200
    )
    assert point == lo == hi == 3.0
    p = st.poi_bootstrap_ci([1.0, 2.0, 3.0], [0.0, 1.5, 2.0], rng=np.random.default_rng(0), reps=500)
    assert p[0] == pytest.approx(6.5 / 9) and 0.0 <= p[1] <= p[0] <= p[2] <= 1.0


def test_stratified_resamples_within_each_task() -> None:
    # task 0 is constant 0, task 1 constant 10: any within-task resample keeps the mean at 5 exactly
    tasks = [np.zeros(3), np.full(2, 10.0)]
    assert st.stratified_bootstrap_ci(tasks, "mean", rng=np.random.default_rng(1), reps=300) == (
        5.0,
        5.0,
        5.0,
    )
    assert st.distinct_resamples(3) == 10
