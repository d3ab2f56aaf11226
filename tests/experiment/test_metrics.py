import math

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.experiment.metrics import METRICS, retry_reduction_pct, seed_metrics, summarize, t_quantile
from robot.experiment.report import failure_rates

scipy_stats = pytest.importorskip("scipy.stats")


def episodes(rows):
    columns = ["iteration", "attempt", "passed", "corrected", "out_of_support", "time_s", "prep_time_s"]
    return pd.DataFrame(rows, columns=columns)


def test_seed_metrics_on_a_hand_counted_run():
    frame = episodes(
        [
            (0, 1, True, False, False, 1.0, 0.1),  # first attempt passes
            (1, 1, False, False, False, 1.0, 0.1),
            (1, 2, False, True, False, 2.0, 0.5),
            (1, 3, True, False, False, 1.0, 0.1),  # recovers after 2 failures
            (2, 1, False, False, True, 1.0, 0.1),
            (2, 2, False, False, False, 1.0, 0.2),  # cap 2 reached
        ]
    )
    m = seed_metrics(frame)
    assert set(m) == set(METRICS)
    assert m["successful_plans"] == 2 and m["failed_iterations"] == 1
    assert m["total_failed_attempts"] == 4
    assert m["recovery_attempts"] == 3  # iteration 1: 2, iteration 2: 1
    assert m["corrected_attempts"] == 1
    assert m["avg_attempts_per_recovery"] == pytest.approx(1.5)
    assert m["avg_time_per_recovery_s"] == pytest.approx(((2.5 + 1.1) + 1.2) / 2)
    assert m["max_attempts"] == 3 and m["tester_calls"] == 6 and m["out_of_support"] == 1


def test_no_recovery_gives_nan_averages_and_no_rows_raise():
    m = seed_metrics(episodes([(0, 1, True, False, False, 1.0, 0.0)]))
    assert math.isnan(m["avg_attempts_per_recovery"]) and math.isnan(m["avg_time_per_recovery_s"])
    with pytest.raises(ValueError, match="no episodes"):
        seed_metrics(episodes([]))


def test_retry_reduction():
    assert retry_reduction_pct(200, 150) == pytest.approx(25.0)
    assert retry_reduction_pct(100, 120) == pytest.approx(-20.0)
    assert math.isnan(retry_reduction_pct(0, 3))


@pytest.mark.parametrize("dof", [1, 2, 4, 9, 30, 200])
def test_t_quantile_matches_scipy(dof):
    for p in (0.5, 0.9, 0.975, 0.995):
        assert t_quantile(p, dof) == pytest.approx(scipy_stats.t.ppf(p, dof), abs=1e-7)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=12))
def test_summary_interval_matches_scipy(values):
    result = summarize(values)
    mean = sum(values) / len(values)
    assert result["mean"] == pytest.approx(mean, abs=1e-9)
    sem = scipy_stats.sem(values) if len(set(values)) > 1 else 0.0
    low, high = (
        scipy_stats.t.interval(0.95, len(values) - 1, loc=mean, scale=sem) if sem > 0 else (mean, mean)
    )
    assert result["ci95"][0] == pytest.approx(low, abs=1e-6) and result["ci95"][1] == pytest.approx(
        high, abs=1e-6
    )


def test_summary_leaves_out_nan_seeds():
    result = summarize([1.0, float("nan"), 3.0])
    assert result["mean"] == 2.0 and result["n_seeds"] == 2 and result["per_seed"] == [1.0, None, 3.0]
    assert summarize([5.0])["ci95"] is None and summarize([float("nan")])["mean"] is None


def test_failure_rates_are_per_window_also_for_a_short_last_block():
    # seed 0: iteration 0 fails twice then passes, 1-3 pass first; iteration 4 (a block of one) fails once
    rows = [(0, 0, False), (0, 0, False), (0, 0, True), (0, 1, True), (0, 2, True), (0, 3, True),
            (0, 4, False), (0, 4, True)]
    rows += [(1, i, True) for i in range(5)]  # seed 1 never fails
    episodes = pd.DataFrame(rows, columns=["seed", "iteration", "passed"])
    centres, rates = failure_rates(episodes, window=4, iterations=5)
    assert centres.tolist() == [2.0, 4.5]
    assert rates.tolist() == [(2 + 0) / 2, (4 * 1 + 0) / 2]  # 2 per 4 iterations; 1 in 1 iteration = 4 per 4
