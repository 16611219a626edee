"""The simulated clock: turn-taking threads, virtual time, reproducible order."""

from __future__ import annotations

import threading
import time

import pytest

from assistio import clock
from assistio.clock import SimulatedClock


def _ticker(name: str, period: float, until: float, log: list[tuple[float, str]],
            stop: clock.Event) -> clock.Thread:  # fmt: skip
    def run() -> None:
        due = clock.now()
        while not stop.is_set() and clock.now() < until:
            log.append((round(clock.now(), 9), name))
            due += period
            clock.sleep_until(due)

    return clock.Thread(target=run, name=name, daemon=True)


def _two_tickers() -> list[tuple[float, str]]:
    log: list[tuple[float, str]] = []
    stop = clock.Event()
    with clock.use(SimulatedClock()):
        threads = [_ticker("fast", 0.01, 100.0, log, stop),
                   _ticker("slow", 0.025, 100.0, log, stop)]  # fmt: skip
        for thread in threads:
            thread.start()
        clock.sleep(100.0)
        stop.set()
        for thread in threads:
            thread.join()
    return log


def test_virtual_time_runs_faster_than_real_time_in_deadline_order() -> None:
    started = time.monotonic()
    log = _two_tickers()
    assert time.monotonic() - started < 5.0  # 100 virtual seconds
    fast = [t for t, name in log if name == "fast"]
    slow = [t for t, name in log if name == "slow"]
    assert len(fast) == 10_000 and len(slow) == 4_000
    assert fast[:3] == [0.0, 0.01, 0.02] and slow[:3] == [0.0, 0.025, 0.05]
    assert [t for t, _ in log] == sorted(t for t, _ in log)


def test_the_same_threads_run_in_the_same_order_every_time() -> None:
    assert _two_tickers() == _two_tickers()


def test_event_wait_times_out_on_virtual_time_or_wakes_at_the_set() -> None:
    event = clock.Event()
    seen: list[tuple[str, float, bool]] = []

    def waiter() -> None:
        first = event.wait(2.0)
        seen.append(("timeout", clock.now(), first))
        second = event.wait(10.0)
        seen.append(("set", clock.now(), second))

    with clock.use(SimulatedClock(start=5.0)):
        thread = clock.Thread(target=waiter, daemon=True)
        thread.start()
        clock.sleep(3.0)
        event.set()
        thread.join()
    assert seen == [("timeout", 7.0, False), ("set", 8.0, True)]


def test_condition_consumer_sees_each_item_at_the_producers_time() -> None:
    cond = clock.Condition()
    items: list[int] = []
    got: list[tuple[float, int]] = []
    done = clock.Event()

    def consume() -> None:
        while len(got) < 5:
            with cond:
                cond.wait_for(lambda: items, timeout=1.0)
                while items:
                    got.append((round(clock.now(), 9), items.pop(0)))
        done.set()

    with clock.use(SimulatedClock()):
        consumer = clock.Thread(target=consume, daemon=True)
        consumer.start()
        for i in range(5):
            clock.sleep(0.5)
            with cond:
                items.append(i)
                cond.notify_all()
        assert done.wait(5.0)
        consumer.join()
    assert got == [(0.5, 0), (1.0, 1), (1.5, 2), (2.0, 3), (2.5, 4)]


def test_a_condition_wait_reports_a_timeout() -> None:
    cond = clock.Condition()
    with clock.use(SimulatedClock()):
        with cond:
            # The attached thread alone: nothing notifies, the clock jumps to the deadline.
            assert cond.wait(0.25) is False
        assert clock.now() == 0.25


def test_a_thread_outside_the_clock_may_not_wait_on_it() -> None:
    errors: list[BaseException] = []

    def outsider() -> None:
        try:
            clock.sleep(1.0)
        except RuntimeError as exc:
            errors.append(exc)

    with clock.use(SimulatedClock()):
        thread = threading.Thread(target=outsider)
        thread.start()
        thread.join()
    assert len(errors) == 1 and "assistio.clock.Thread" in str(errors[0])


def test_one_clock_attaches_to_one_thread() -> None:
    sim = SimulatedClock()
    with clock.use(sim), pytest.raises(RuntimeError, match="one thread"):
        sim.attach()


def test_the_real_clock_is_the_default_and_comes_back() -> None:
    assert isinstance(clock.current(), clock.RealClock)
    with clock.use(SimulatedClock()):
        assert isinstance(clock.current(), SimulatedClock)
    assert isinstance(clock.current(), clock.RealClock)
    before = time.monotonic()
    assert before <= clock.now() <= time.monotonic()
    event = clock.Event()
    started = time.monotonic()
    assert event.wait(0.02) is False
    assert time.monotonic() - started >= 0.015
    thread = clock.Thread(target=event.set)
    thread.start()
    thread.join()
    assert event.is_set()
