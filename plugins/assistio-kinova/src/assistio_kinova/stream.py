"""The 100 Hz velocity stream: the driver's own thread re-sending the latest command.

The Jaco's controller consumes one trajectory point every 10 ms and stops when no
point comes, so velocity commands must be re-sent at exactly that rate: slower and
the arm stutters, faster and the points queue up in the controller's FIFO and the
arm keeps moving after the stream ends. Each part of the held command (arm motion,
fingers) is sent only while younger than `timeout`; once both are stale the stream
erases the FIFO and goes silent, so the arm stops within one controller cycle.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from assistio import clock
from assistio.messages import Vector, is_fresh
from assistio_kinova.api import KinovaAPI
from assistio_kinova.sdk import HandMode, PositionType, TrajectoryPoint
from assistio_kinova.units import angular_info, cartesian_info, fingers

__all__ = ["PERIOD", "Held", "StreamStats", "VelocityStream", "still", "velocity_point"]

#: The controller's cycle, s.
PERIOD = 0.01
_JOIN_TIMEOUT = 2.0


@dataclass(frozen=True, slots=True)
class Held:
    """The latest command, in SDK units, and the monotonic time each part was commanded."""

    kind: PositionType  # ANGULAR_VELOCITY (deg/s) or CARTESIAN_VELOCITY (m/s, rad/s)
    motion: Vector
    motion_t: float
    finger: float  # finger units/s, + closes
    finger_t: float

    def point(self, now: float, timeout: float) -> TrajectoryPoint | None:
        """The point to send now, or None when every part is older than `timeout`."""
        moving = is_fresh(self.motion_t, now, timeout)
        gripping = is_fresh(self.finger_t, now, timeout)
        if not (moving or gripping):
            return None
        motion = self.motion if moving else np.zeros_like(self.motion)
        return velocity_point(self.kind, motion, self.finger if gripping else 0.0)


def velocity_point(kind: PositionType, motion: Vector, finger: float) -> TrajectoryPoint:
    """A velocity point: joints (deg/s) or tool twist (m/s, rad/s), fingers in units/s."""
    point = TrajectoryPoint()
    position = point.Position
    position.Type = int(kind)
    if kind is PositionType.ANGULAR_VELOCITY:
        position.Actuators = angular_info(motion)
    elif kind is PositionType.CARTESIAN_VELOCITY:
        position.CartesianPosition = cartesian_info(motion)
    else:
        raise ValueError(f"not a velocity point type: {kind!r}")
    position.HandMode = int(HandMode.VELOCITY_MODE)
    position.Fingers = fingers(finger)
    return point


def still(t: float) -> Held:
    """Zero joint and finger velocity, commanded at `t`."""
    return Held(PositionType.ANGULAR_VELOCITY, np.zeros(7), t, 0.0, t)


@dataclass(slots=True)
class StreamStats:
    points: int = 0  # points sent
    resyncs: int = 0  # cycles so late that the schedule restarted instead of bursting
    expiries: int = 0  # times the stream went silent because the command was too old
    last_sent: float | None = None  # monotonic time of the last point


class VelocityStream:
    """Sends `Held.point()` every PERIOD on an absolute schedule, in its own thread."""

    def __init__(self, api: KinovaAPI, name: str, timeout: float) -> None:
        self.api = api
        self.name = name
        self.timeout = timeout
        self.stats = StreamStats()
        self.error: BaseException | None = None
        self._held = still(clock.now())
        self._cycle = threading.Lock()  # held by the thread during one cycle
        self._paused = False
        self._sending = False
        self._stop = clock.Event()
        self._thread: clock.Thread | None = None

    # Any thread ------------------------------------------------------------------------
    def hold(self, held: Held) -> None:
        """Make `held` the command the next cycles send."""
        self._held = held  # one reference assignment: atomic for the stream thread

    @property
    def held(self) -> Held:
        return self._held

    @property
    def sending(self) -> bool:
        """Whether the last cycle sent a point."""
        return self._sending

    def pause(self) -> None:
        """Stop sending and return once no cycle is in progress (e.g. for MoveHome)."""
        with self._cycle:
            self._paused = True
            self._sending = False

    def resume(self) -> None:
        with self._cycle:
            self._paused = False

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        self._stop.clear()
        self._thread = clock.Thread(
            target=self._run, name=f"assistio-{self.name}-stream", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop and join the thread; idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(_JOIN_TIMEOUT)
        self._sending = False

    # The thread ------------------------------------------------------------------------
    def _run(self) -> None:
        # More than a cycle late: skip the lost cycles, never burst into the FIFO.
        ticker = clock.Ticker(PERIOD, max_lag=PERIOD)
        try:
            while not self._stop.is_set():
                with self._cycle:
                    if not self._paused:
                        self._cycle_once(clock.now())
                ticker.wait(self._stop)
                self.stats.resyncs = ticker.rephased
        except Exception as exc:  # surfaced by Jaco.check(), never swallowed
            self.error = exc
            self._sending = False

    def _cycle_once(self, now: float) -> None:
        point = self._held.point(now, self.timeout)
        if point is None:
            if self._sending:  # the command expired: drop what is queued, then go silent
                self._sending = False
                self.stats.expiries += 1
                self.api.call("EraseAllTrajectories")
            return
        self.api.send(point)
        self._sending = True
        self.stats.points += 1
        self.stats.last_sent = now
