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
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Protocol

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

    __slots__ = ("go", "name", "notified", "token", "waiting_on")

    def __init__(self, name: str) -> None:
        self.name = name
        self.go = threading.Event()
        self.token = 0  # bumped whenever the participant is woken: stale timers are skipped
        self.waiting_on: object | None = None
        self.notified = False


class SimulatedClock:
    """Virtual time, advanced only when every participating thread waits.

    Participants are the thread that called `use()` and every `assistio.clock.Thread`
    started under it. One of them holds the turn; a wait hands the turn to the next
    thread that is ready (woken by an event, a notify or a new start, first come first
    served), or else advances time to the earliest deadline (ties in the order they
    were set). Threads that are not participants (a log writer, say) run freely in
    real time but may not wait on this clock.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._now = float(start)
        self._seq = itertools.count()
        self._participants: dict[threading.Thread, _Participant] = {}
        self._ready: deque[_Participant] = deque()
        self._timers: list[tuple[float, int, int, _Participant]] = []
        self._waiters: dict[int, list[_Participant]] = {}
        self._holder: _Participant | None = None
        self._closed = False
        self.handoffs = 0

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
            participant = _Participant(thread.name)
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
            participant = _Participant(thread.name)
            self._participants[thread] = participant
            self._holder = participant

    def detach(self) -> None:
        """The attached thread leaves; whatever still participates stays parked forever."""
        with self._lock:
            self._closed = True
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
                return False  # every participant waits for something none of them will do
            deadline, _, token, nxt = heapq.heappop(self._timers)
            if token != nxt.token:
                continue  # woken earlier by a notify, or gone
            self._now = max(self._now, deadline)
            self._unwait(nxt)
            break
        nxt.token += 1
        self._holder = nxt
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

    @staticmethod
    def _await_turn(participant: _Participant) -> None:
        participant.go.wait()
        participant.go.clear()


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
    """`threading.Event` whose waits follow the current clock."""

    def __init__(self) -> None:
        self._flag = threading.Event()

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
    """`threading.Condition` (on a plain lock) whose waits follow the current clock."""

    def __init__(self, lock: threading.Lock | None = None) -> None:
        self._lock = lock if lock is not None else threading.Lock()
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
        self._finished = Event()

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
