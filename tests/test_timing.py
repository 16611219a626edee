"""Cycle timing: percentiles of the log histogram, deadlines that do not drift, overruns."""

from __future__ import annotations

import numpy as np
import pytest

from assistio import clock
from assistio.clock import SimulatedClock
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
    with clock.use(SimulatedClock()):  # exact times: the schedule, not the machine's load
        timer = CycleTimer(0.005)
        start = timer.start()
        starts = []
        for i in range(60):
            starts.append(timer.begin_tick())
            if i == 30:
                clock.sleep(0.02)  # four periods: one overrun, re-phased, not bunched
            timer.end_work()
    assert timer.overruns == 1
    gaps = np.round(np.diff(starts), 9)
    assert set(gaps[:30]) == {0.005}  # no drift up to the stall
    assert gaps[30] == 0.02  # the late tick starts when the stall ends ...
    assert set(gaps[31:]) == {0.005}  # ... and the next ones one period apart from it
    assert starts[0] == start and starts[30] - start == pytest.approx(30 * 0.005)
    summary = timer.summary()
    assert summary.ticks == 60 and summary.overruns == 1
    assert summary.jitter_max_us == pytest.approx(15_000, rel=0.02)  # 20 ms - one period
    assert "60 ticks" in summary.format()


def test_a_late_tick_within_one_period_keeps_the_schedule() -> None:
    with clock.use(SimulatedClock()):
        timer = CycleTimer(0.01)
        start = timer.start()
        starts = []
        for i in range(5):
            starts.append(timer.begin_tick())
            if i == 1:
                clock.sleep(0.015)  # the next tick starts 5 ms late: no overrun
    assert timer.overruns == 0
    assert np.round(np.array(starts) - start, 9).tolist() == [0.0, 0.01, 0.025, 0.03, 0.04]
