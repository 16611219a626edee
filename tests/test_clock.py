"""The simulated clock: turn-taking threads, virtual time, reproducible order."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from assistio import clock, config
from assistio.arm import Arm, ArmCapabilities, CommandMode
from assistio.clock import SimulatedClock
from assistio.errors import ClockDeadlock
from assistio.messages import ArmCommand, ArmState
from assistio.runner import EXIT_ERROR, Runner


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
    assert time.monotonic() - started < 100.0  # 100 virtual seconds; the speed: benchmarks/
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


def _off_the_clock(body: Callable[[], None], hang_guard: float = 10.0) -> None:
    """Run `body` in a plain thread, so that a hang fails the test instead of stalling it."""
    errors: list[BaseException] = []

    def run() -> None:
        try:
            body()
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(hang_guard)
    assert not thread.is_alive(), "hung: the deadlock was never reported"
    if errors:
        raise errors[0]


def test_two_threads_waiting_for_each_other_raise_a_deadlock_naming_both() -> None:
    a_set, b_set = clock.Event("b's reply"), clock.Event("a's reply")
    caught: list[ClockDeadlock] = []
    times: list[float] = []

    def body() -> None:
        with clock.use(SimulatedClock(start=3.0, deadlock_after=0.2)):
            a = clock.Thread(target=lambda: a_set.wait(), name="a", daemon=True)
            b = clock.Thread(target=lambda: b_set.wait(), name="b", daemon=True)
            a.start()
            b.start()
            with pytest.raises(ClockDeadlock) as raised:
                a.join()
            caught.append(raised.value)
            times.append(clock.now())
            a_set.set()  # the deadlock broken, the clock goes on as before
            b_set.set()
            a.join()
            b.join()
            assert not a.is_alive() and not b.is_alive()

    _off_the_clock(body)
    message = str(caught[0])
    assert "\n" not in message
    assert "'a' waits for b's reply (test_clock.py:" in message
    assert "'b' waits for a's reply (test_clock.py:" in message
    assert "waits for thread 'a' to finish (test_clock.py:" in message
    assert times == [3.0]  # no virtual time passes in a deadlock


def test_a_wait_on_a_thread_off_the_clock_is_not_a_deadlock() -> None:
    reply = clock.Event()
    got: list[bool] = []

    def body() -> None:
        with clock.use(SimulatedClock(deadlock_after=5.0)):
            # A socket reader, say: it runs in real time and sets the event later.
            threading.Timer(0.05, reply.set).start()
            got.append(reply.wait())

    _off_the_clock(body)
    assert got == [True]


def test_a_deadlock_needs_a_positive_grace() -> None:
    with pytest.raises(ValueError, match="positive"):
        SimulatedClock(deadlock_after=0.0)


class StuckArm(Arm):
    """A driver whose I/O thread waits for a reply that never comes: `read()` never returns."""

    def runs_on_simulated_clock(self) -> bool:
        return True

    @property
    def capabilities(self) -> ArmCapabilities:
        return ArmCapabilities("generic-6dof", 6, frozenset({CommandMode.JOINT_VELOCITY}), 100.0)

    def _on_configure(self) -> None:
        self._reply = clock.Event("the controller's reply")
        self._first_state = clock.Event("the first state")
        self._io = clock.Thread(target=self._reply.wait, name="stuck-io", daemon=True)

    def _on_activate(self) -> None:
        self._io.start()

    def _on_close(self) -> None:
        self._reply.set()
        self._io.join()

    def _read(self) -> ArmState:
        self._first_state.wait()
        return ArmState(clock.now(), np.zeros(6), np.zeros(6))

    def _write(self, command: ArmCommand) -> ArmCommand:
        return command

    def _stop(self, command: ArmCommand) -> ArmCommand:
        return command


STUCK_PIPELINE = """
[pipeline]
rate = 100
clock = "simulated"
status = false

[interface]
plugin = "scripted"
rate_hz = 100
steps = [{ t = 0.0, channels = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }]

[[filters]]
plugin = "axes-to-twist"

[arm]
plugin = "test_clock:StuckArm"
"""


def test_a_deadlocked_simulated_run_ends_with_one_line_and_exit_1(tmp_path: Path) -> None:
    path = tmp_path / "stuck.toml"
    path.write_text(STUCK_PIPELINE)
    cfg = config.load(path)
    results = []
    _off_the_clock(lambda: results.append(Runner(cfg, duration=1.0).run()))
    (result,) = results
    assert result.exit_code == EXIT_ERROR
    assert result.reason.startswith("ClockDeadlock: ") and "\n" not in result.reason
    assert "'stuck-io' waits for the controller's reply" in result.reason
    assert "waits for the first state (test_clock.py:" in result.reason
