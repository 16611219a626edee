"""Cycle timing: percentiles of the log histogram, deadlines that do not drift, overruns."""

from __future__ import annotations

import time

import numpy as np
import pytest

from assistio.timing import CycleTimer, LogHistogram


def test_histogram_percentiles_are_within_two_percent() -> None:
    rng = np.random.default_rng(1)
    values = rng.lognormal(mean=4.0, sigma=1.0, size=20_000)
    h = LogHistogram()
    for v in values:
        h.add(float(v))
    for q in (50, 90, 99):
        assert h.percentile(q) == pytest.approx(np.percentile(values, q), rel=0.02)
    assert h.max_us == pytest.approx(values.max())


def test_empty_histogram_is_nan() -> None:
    assert np.isnan(LogHistogram().percentile(50))


def test_fixed_rate_without_drift_and_an_overrun_is_counted() -> None:
    timer = CycleTimer(0.005)
    start = timer.start()
    starts = []
    for i in range(60):
        starts.append(timer.begin_tick())
        if i == 30:
            time.sleep(0.02)  # four periods: one overrun, re-phased, not bunched
        timer.end_work()
    assert timer.overruns >= 1  # the stall; a loaded machine may add more
    gaps = np.diff(starts)
    assert gaps.min() > 0.003  # missed ticks are skipped, never run back to back
    before = starts[30] - start
    assert before == pytest.approx(30 * 0.005, abs=0.004)  # no drift up to the stall
    summary = timer.summary()
    assert summary.ticks == 60 and summary.overruns == timer.overruns
    assert summary.jitter_max_us > 10_000
    assert "60 ticks" in summary.format()
