"""Time for everything that runs in a pipeline: the real clock, or a simulated one.

A simulated study is the same pipeline (runner, drivers, emulators, simulated people,
each on its own thread) run faster than real time and reproducibly. That needs every
thread to take its time from one place, so the threads of a pipeline use this module
instead of `time` and `threading` for the four things that involve time: `now()`,
`sleep()`, `Event` and `Condition` waits, and `Thread`s.

Under the default `RealClock` these are thin wrappers of `time.monotonic`, `time.sleep`
and `threading`. Under a `SimulatedClock` (installed with `use()`), the threads started
as `assistio.clock.Thread` take turns: exactly one runs at a time, and when every one is
waiting the clock jumps to the earliest deadline. A run's events then happen in the same
order every time, and as fast as the computer can compute them.

The rules a participating thread must keep: wait only through this module (never
`time.sleep`, a bare `threading.Event` or socket I/O), and never wait while holding a
lock another participant needs. Devices that talk to real sockets or hardware cannot
keep them; they say so with `runs_on_simulated_clock()` and the runner refuses them.

If every participant waits with no deadline, nothing on the clock can wake them. A
thread outside the clock may still set what one of them waits for, so the clock allows
it `deadlock_after` seconds of wall time; after that it raises `ClockDeadlock`, naming
each participant and where it waits, in the thread that called `use()`.
"""

from __future__ import annotations

import heapq
import itertools
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from assistio.errors import ClockDeadlock

__all__ = [
    "Clock",
    "Condition",
    "Event",
    "RealClock",
    "SimulatedClock",
    "Thread",
    "Ticker",
    "current",
    "now",
    "sleep",
    "sleep_until",
    "use",
]


class Clock(Protocol):
    """What `now()`, `sleep()`, `Event`, `Condition` and `Thread` delegate to."""

    def now(self) -> float: ...

    def sleep_until(self, deadline: float) -> None: ...

    def wait_event(self, event: Event, timeout: float | None) -> bool: ...

    def wait_condition(self, condition: Condition, timeout: float | None) -> bool: ...

    def notify(self, waitable: object) -> None: ...

    def register(self, thread: threading.Thread) -> None: ...

    def enter(self, thread: threading.Thread) -> None: ...

    def leave(self, thread: threading.Thread) -> None: ...

    def is_participant(self) -> bool: ...


class RealClock:
    """The host's monotonic clock; threads run freely."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        delay = deadline - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)

    def wait_event(self, event: Event, timeout: float | None) -> bool:
        return event._flag.wait(timeout)

    def wait_condition(self, condition: Condition, timeout: float | None) -> bool:
        return condition._cond.wait(timeout)

    def notify(self, waitable: object) -> None:
        pass

    def register(self, thread: threading.Thread) -> None:
        pass

    def enter(self, thread: threading.Thread) -> None:
        pass

    def leave(self, thread: threading.Thread) -> None:
        pass

    def is_participant(self) -> bool:
        return False


class _Participant:
    """One thread's turn-taking state under a simulated clock."""

    __slots__ = ("error", "go", "name", "notified", "thread", "token", "waiting_on")

    def __init__(self, thread: threading.Thread) -> None:
        self.thread = thread
        self.name = thread.name
        self.go = threading.Event()
        self.token = 0  # bumped whenever the participant is woken: stale timers are skipped
        self.waiting_on: object | None = None
        self.notified = False
        self.error: BaseException | None = None  # raised from its wait when it next runs

    def describe(self) -> str:
        """Who waits for what, and where: one clause of a deadlock report."""
        what = getattr(self.waiting_on, "description", "its turn")
        return f"{self.name!r} waits for {what} ({_wait_site(self.thread)})"


def _wait_site(thread: threading.Thread) -> str:
    """The caller's line of the clock call `thread` is blocked in (a deadlock report)."""
    frame = sys._current_frames().get(thread.ident or -1)
    seen_clock = False
    while frame is not None:
        in_clock = frame.f_code.co_filename == __file__
        if seen_clock and not in_clock:
            code = frame.f_code
            return f"{Path(code.co_filename).name}:{frame.f_lineno} in {code.co_name}"
        seen_clock = seen_clock or in_clock
        frame = frame.f_back
    return "location unknown"


class SimulatedClock:
    """Virtual time, advanced only when every participating thread waits.

    Participants are the thread that called `use()` and every `assistio.clock.Thread`
    started under it. One of them holds the turn; a wait hands the turn to the next
    thread that is ready (woken by an event, a notify or a new start, first come first
    served), or else advances time to the earliest deadline (ties in the order they
    were set). Threads that are not participants (a log writer, say) run freely in
    real time but may not wait on this clock.

    When all participants wait with no deadline and `deadlock_after` seconds of wall
    time pass without a notification, the `use()` thread is woken with `ClockDeadlock`.
    """

    def __init__(self, start: float = 0.0, *, deadlock_after: float = 0.5) -> None:
        if not deadlock_after > 0.0:
            raise ValueError(f"deadlock_after must be positive, got {deadlock_after}")
        self._lock = threading.Lock()
        self._now = float(start)
        self._seq = itertools.count()
        self._participants: dict[threading.Thread, _Participant] = {}
        self._ready: deque[_Participant] = deque()
        self._timers: list[tuple[float, int, int, _Participant]] = []
        self._waiters: dict[int, list[_Participant]] = {}
        self._holder: _Participant | None = None
        self._owner: _Participant | None = None
        self._closed = False
        self.handoffs = 0
        # Deadlock watch: a stall is every participant parked with no deadline.
        self._deadlock_after = deadlock_after
        self._stalls = itertools.count()
        self._stall: int | None = None
        self._stall_changed = threading.Condition(self._lock)
        self._watchdog: threading.Thread | None = None

    # Time -------------------------------------------------------------------------------
    def now(self) -> float:
        return self._now

    def sleep_until(self, deadline: float) -> None:
        me = self._me()
        with self._lock:
            kept = self._park(me, max(deadline, self._now), None)
        if not kept:
            self._await_turn(me)

    # Waits ------------------------------------------------------------------------------
    def wait_event(self, event: Event, timeout: float | None) -> bool:
        me = self._me()
        with self._lock:
            if event.is_set():
                return True
            if timeout is not None and timeout <= 0.0:
                return False
            kept = self._park(me, self._deadline(timeout), event)
        if not kept:
            self._await_turn(me)
        return event.is_set()

    def wait_condition(self, condition: Condition, timeout: float | None) -> bool:
        """Release the condition's lock, wait for a notify or the timeout, re-acquire."""
        me = self._me()
        with self._lock:
            kept = self._park(me, self._deadline(timeout), condition)
        condition._lock.release()
        try:
            if not kept:
                self._await_turn(me)
        finally:
            condition._lock.acquire()
        return me.notified

    def notify(self, waitable: object) -> None:
        with self._lock:
            waiters = self._waiters.pop(id(waitable), ())
            for participant in waiters:
                participant.waiting_on = None
                participant.notified = True
                participant.token += 1
                self._ready.append(participant)
            if waiters and self._holder is None:
                self._pass_turn()

    # Participants -----------------------------------------------------------------------
    def register(self, thread: threading.Thread) -> None:
        with self._lock:
            participant = _Participant(thread)
            self._participants[thread] = participant
            self._ready.append(participant)
            if self._holder is None:
                self._pass_turn()

    def enter(self, thread: threading.Thread) -> None:
        with self._lock:
            participant = self._participants[thread]
        self._await_turn(participant)

    def leave(self, thread: threading.Thread) -> None:
        with self._lock:
            participant = self._participants.pop(thread, None)
            if participant is None:
                return
            self._forget(participant)
            if self._holder is participant:
                self._pass_turn()

    def is_participant(self) -> bool:
        return threading.current_thread() in self._participants

    def attach(self) -> None:
        """Make the calling thread a participant holding the turn (see `use()`)."""
        thread = threading.current_thread()
        with self._lock:
            if self._holder is not None or self._participants:
                raise RuntimeError("a simulated clock can be attached to one thread only")
            participant = _Participant(thread)
            self._participants[thread] = participant
            self._holder = self._owner = participant

    def detach(self) -> None:
        """The attached thread leaves; whatever still participates stays parked forever."""
        with self._lock:
            self._closed = True
            self._stall_changed.notify()
        self.leave(threading.current_thread())

    @property
    def participants(self) -> list[str]:
        with self._lock:
            return [p.name for p in self._participants.values()]

    # Internals (all `_park`/`_pass_turn`/`_forget` callers hold `_lock`) ----------------
    def _me(self) -> _Participant:
        participant = self._participants.get(threading.current_thread())
        if participant is None:
            raise RuntimeError(
                f"thread {threading.current_thread().name!r} waits on a simulated clock it "
                "does not take part in; start it as assistio.clock.Thread"
            )
        return participant

    def _deadline(self, timeout: float | None) -> float | None:
        return None if timeout is None else self._now + max(timeout, 0.0)

    def _park(self, me: _Participant, deadline: float | None, waitable: object | None) -> bool:
        """Wait for `waitable` or `deadline`; True if the turn came straight back to `me`."""
        if self._holder is not me:
            raise RuntimeError(f"thread {me.name!r} waits without holding the turn")
        me.notified = False
        if deadline is not None:
            heapq.heappush(self._timers, (deadline, next(self._seq), me.token, me))
        if waitable is not None:
            me.waiting_on = waitable
            self._waiters.setdefault(id(waitable), []).append(me)
        return self._pass_turn(me)

    def _pass_turn(self, parking: _Participant | None = None) -> bool:
        """Give the turn to the next participant; wake it unless it is `parking` itself
        (a thread alone at the earliest deadline just carries on)."""
        self._holder = None
        if self._closed:
            return False
        while True:
            if self._ready:
                nxt = self._ready.popleft()
                break
            if not self._timers:
                self._stalled()  # every participant waits for something none of them does
                return False
            deadline, _, token, nxt = heapq.heappop(self._timers)
            if token != nxt.token:
                continue  # woken earlier by a notify, or gone
            self._now = max(self._now, deadline)
            self._unwait(nxt)
            break
        nxt.token += 1
        self._holder = nxt
        self._stall = None
        self.handoffs += 1
        if nxt is parking:
            return True
        nxt.go.set()
        return False

    def _unwait(self, participant: _Participant) -> None:
        waitable, participant.waiting_on = participant.waiting_on, None
        if waitable is not None:
            waiters = self._waiters.get(id(waitable), [])
            if participant in waiters:
                waiters.remove(participant)
            if not waiters:
                self._waiters.pop(id(waitable), None)

    def _forget(self, participant: _Participant) -> None:
        self._unwait(participant)
        participant.token += 1
        if participant in self._ready:
            self._ready.remove(participant)

    # Deadlock watch ---------------------------------------------------------------------
    def _stalled(self) -> None:
        """Start a stall and have the watchdog (a thread off the clock) time it."""
        self._stall = next(self._stalls)
        if self._watchdog is None:
            self._watchdog = threading.Thread(
                target=self._watch, name="simulated-clock-watchdog", daemon=True
            )
            self._watchdog.start()
        self._stall_changed.notify()

    def _watch(self) -> None:
        with self._lock:
            while not self._closed:
                stall = self._stall
                if stall is None:
                    self._stall_changed.wait()
                    continue
                end = time.monotonic() + self._deadlock_after
                while self._stall == stall and not self._closed:
                    remaining = end - time.monotonic()
                    if remaining <= 0.0:
                        self._break_deadlock()
                        break
                    self._stall_changed.wait(remaining)

    def _break_deadlock(self) -> None:
        """Give the turn to the `use()` thread with `ClockDeadlock` to raise."""
        owner = self._owner
        assert owner is not None and self._holder is None  # a stall parks every participant
        report = "; ".join(p.describe() for p in self._participants.values())
        owner.error = ClockDeadlock(
            "every thread on the simulated clock waits with no deadline and nothing set "
            f"what they wait for in {self._deadlock_after:g} s of wall time: {report}"
        )
        self._unwait(owner)
        owner.token += 1
        self._holder = owner
        self._stall = None
        owner.go.set()

    @staticmethod
    def _await_turn(participant: _Participant) -> None:
        participant.go.wait()
        participant.go.clear()
        error, participant.error = participant.error, None
        if error is not None:
            raise error


_current: Clock = RealClock()


def current() -> Clock:
    """The clock in use: `RealClock` unless inside `use()`."""
    return _current


@contextmanager
def use(clock: SimulatedClock) -> Iterator[SimulatedClock]:
    """Run the body, and every `Thread` it starts, on `clock`; the caller participates."""
    global _current
    previous = _current
    _current = clock
    clock.attach()
    try:
        yield clock
    finally:
        clock.detach()
        _current = previous


def now() -> float:
    """Seconds on the current clock (`time.monotonic()` unless simulated)."""
    return _current.now()


def sleep_until(deadline: float) -> None:
    _current.sleep_until(deadline)


def sleep(seconds: float) -> None:
    clock = _current
    clock.sleep_until(clock.now() + seconds)


class Event:
    """`threading.Event` whose waits follow the current clock.

    `description` names what the event stands for in a `ClockDeadlock` report.
    """

    def __init__(self, description: str = "an Event") -> None:
        self._flag = threading.Event()
        self.description = description

    def is_set(self) -> bool:
        return self._flag.is_set()

    def set(self) -> None:
        self._flag.set()
        _current.notify(self)

    def clear(self) -> None:
        self._flag.clear()

    def wait(self, timeout: float | None = None) -> bool:
        return _current.wait_event(self, timeout)


class Condition:
    """`threading.Condition` (on a plain lock) whose waits follow the current clock.

    `description` names what the condition stands for in a `ClockDeadlock` report.
    """

    def __init__(
        self, lock: threading.Lock | None = None, description: str = "a Condition"
    ) -> None:
        self._lock = lock if lock is not None else threading.Lock()
        self.description = description
        self._cond = threading.Condition(self._lock)

    def __enter__(self) -> bool:
        return self._cond.__enter__()

    def __exit__(self, *exc: object) -> None:
        self._cond.__exit__(*exc)

    def wait(self, timeout: float | None = None) -> bool:
        return _current.wait_condition(self, timeout)

    def wait_for(self, predicate: Callable[[], Any], timeout: float | None = None) -> Any:
        result = predicate()
        end = None if timeout is None else _current.now() + timeout
        while not result:
            remaining = None if end is None else end - _current.now()
            if remaining is not None and remaining <= 0.0:
                break
            self.wait(remaining)
            result = predicate()
        return result

    def notify_all(self) -> None:
        self._cond.notify_all()
        _current.notify(self)


class Thread(threading.Thread):
    """A thread that takes part in a simulated clock started around it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._clock: Clock = _current
        self._finished = Event(f"thread {self.name!r} to finish")

    def start(self) -> None:
        self._clock = _current
        self._clock.register(self)
        try:
            super().start()
        except BaseException:
            self._clock.leave(self)
            raise

    def run(self) -> None:
        clock = self._clock
        clock.enter(self)
        try:
            super().run()
        finally:
            self._finished.set()
            clock.leave(self)

    def join(self, timeout: float | None = None) -> None:
        waits_its_turn = self._clock.is_participant() and self.is_alive()
        if waits_its_turn and not self._finished.wait(timeout):
            return  # timed out on the clock
        super().join(timeout)


class Ticker:
    """Deadlines `period` apart on the current clock, for a device's own cycle.

    A thread that falls behind runs the late cycles back to back, as a real-time
    controller catches up; only one more than `max_lag` behind skips the lost cycles
    whole (counted in `skipped`, the phase kept), so a suspended host does not cause a
    burst.
    """

    def __init__(self, period: float, *, max_lag: float = float("inf")) -> None:
        if period <= 0.0:
            raise ValueError(f"period must be positive, got {period}")
        self.period = period
        self.max_lag = max_lag
        self.due = _current.now()
        self.skipped = 0
        self.rephased = 0

    def wait(self, stop: Event) -> None:
        """Sleep until the next deadline, or until `stop` is set."""
        self.due += self.period
        delay = self.due - _current.now()
        if delay > 0.0:
            stop.wait(delay)
        elif delay < -self.max_lag:
            lost = int(-delay / self.period)
            self.skipped += lost
            self.rephased += 1
            self.due += lost * self.period
