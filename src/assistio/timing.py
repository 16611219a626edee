"""Fixed-rate loop timing: deadlines that never drift, and jitter statistics.

Statistics go into a log-spaced histogram, so a run of any length costs constant
memory and one `math.log` per tick, yet p50/p99 stay within about 2 %.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from assistio import clock

_BINS_PER_E = 50  # histogram resolution: bin width ~2 % of the value
_MAX_US = 10_000_000  # 10 s


class LogHistogram:
    """Counts of non-negative durations (µs) in log-spaced bins; percentiles from counts."""

    def __init__(self) -> None:
        # A list, not an array: one Python-level increment per tick is the hot path.
        self._counts = [0] * (int(math.log1p(_MAX_US) * _BINS_PER_E) + 2)
        self.count = 0
        self.max_us = 0.0

    def add(self, us: float) -> None:
        us = min(max(us, 0.0), _MAX_US)
        self._counts[int(math.log1p(us) * _BINS_PER_E)] += 1
        self.count += 1
        if us > self.max_us:
            self.max_us = us

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100) in µs, at the bin centre."""
        if self.count == 0:
            return math.nan
        rank = q / 100.0 * (self.count - 1)
        idx = int(np.searchsorted(np.cumsum(self._counts), rank, side="right"))
        return math.expm1((idx + 0.5) / _BINS_PER_E)


@dataclass(frozen=True, slots=True)
class TimingSummary:
    ticks: int
    period_s: float
    mean_period_s: float
    jitter_p50_us: float
    jitter_p99_us: float
    jitter_max_us: float
    work_p50_us: float
    work_p99_us: float
    overruns: int

    def format(self) -> str:
        return (
            f"{self.ticks} ticks at {1 / self.period_s:.0f} Hz (mean period "
            f"{self.mean_period_s * 1e3:.3f} ms), jitter p50 {self.jitter_p50_us:.0f} µs, "
            f"p99 {self.jitter_p99_us:.0f} µs, max {self.jitter_max_us:.0f} µs; work p50 "
            f"{self.work_p50_us:.0f} µs, p99 {self.work_p99_us:.0f} µs; {self.overruns} overruns"
        )


class CycleTimer:
    """Absolute deadlines at a fixed period; a late tick is counted, never caught up on.

    Deadlines and jitter follow `assistio.clock` (zero jitter under a simulated clock);
    work is the host's time from the start of a tick to `end_work()`, what the tick costs
    whatever the clock. A tick that starts more than one period late is an
    overrun: the schedule is re-phased so missed ticks are skipped, not bunched.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self._clock = clock.now
        self.jitter = LogHistogram()
        self.work = LogHistogram()
        self.overruns = 0
        self.ticks = 0
        self._deadline = 0.0
        self._first = 0.0
        # Deadlines are phase + n * period, never a running sum, so a 10 s run at 100 Hz
        # makes 1000 ticks, not 1001 from the rounding of a thousand additions.
        self._phase = 0.0
        self._n = 0
        self._tick_start = 0.0
        self._work_start = 0.0
        self.last_work = 0.0
        self.last_late = 0.0

    def start(self) -> float:
        now = self._clock()
        self._deadline = self._phase = self._first = now
        self._n = 0
        return now

    def begin_tick(self) -> float:
        """Sleep until the next deadline; return the tick's start time."""
        clock.sleep_until(self._deadline)
        now = self._clock()
        self._work_start = time.perf_counter()
        late = now - self._deadline
        if late > self.period:
            self.overruns += 1
            self._phase, self._n = now, 0  # re-phase: skip the ticks we missed
        self.last_late = late
        self.jitter.add(late * 1e6)
        self._tick_start = now
        self._n += 1
        self._deadline = self._phase + self._n * self.period
        self.ticks += 1
        return now

    def end_work(self) -> float:
        """Mark the end of the tick's work; returns its duration in seconds."""
        self.last_work = time.perf_counter() - self._work_start
        self.work.add(self.last_work * 1e6)
        return self.last_work

    def summary(self) -> TimingSummary:
        span = self._tick_start - self._first
        mean = span / (self.ticks - 1) if self.ticks > 1 else self.period
        return TimingSummary(
            ticks=self.ticks,
            period_s=self.period,
            mean_period_s=mean,
            jitter_p50_us=self.jitter.percentile(50),
            jitter_p99_us=self.jitter.percentile(99),
            jitter_max_us=self.jitter.max_us,
            work_p50_us=self.work.percentile(50),
            work_p99_us=self.work.percentile(99),
            overruns=self.overruns,
        )
