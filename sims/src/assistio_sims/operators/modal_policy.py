"""How a person reaches a goal pose through a modal interface (`modal-control`).

People on a sip/puff work one dimension at a time: they pick the mode with the
largest remaining error, switch to it the shorter way round the mode cycle, one hard
action per switch while watching the mode display, hold a soft action until the error
is small (letting go a little early, since the arm keeps moving while they release),
and pick again. The policy turns that into one intended `SipPuff` per 120 Hz step for
a `SipPuffOperator`, which adds the physical errors; the policy notices the mode
switches it did not ask for on the display and re-plans from there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import pinocchio as pin

from assistio.filters.modal_control import MODES
from assistio.messages import SipPuff, Vector

#: The modes that move the tool: x, y, z, roll, pitch, yaw = the twist's six axes.
MOTION_DIMENSIONS = 6
_RATE_TAU_S = 0.1  # smoothing of the observed approach speed


@dataclass(frozen=True, slots=True)
class Goal:
    """A tool pose to reach in the arm's base frame; `rotation` None: any orientation."""

    position: Vector
    rotation: Vector | None = None

    @classmethod
    def from_rpy(cls, position: Sequence[float], rpy: Sequence[float] | None = None) -> Goal:
        """Roll, pitch, yaw (rad) as pinocchio composes them: R = Rz(yaw) Ry(pitch) Rx(roll)."""
        rotation = None if rpy is None else pin.rpy.rpyToMatrix(*map(float, rpy))
        return cls(np.asarray(position, dtype=float), rotation)


def pose_error(goal: Goal, position: Vector, rotation: Vector) -> Vector:
    """What is left to go, [dx dy dz rx ry rz] in base axes (zero where unconstrained).

    The rotation part is the rotation vector of R_goal R^T, expressed in the base frame:
    its components are what base-frame angular velocities, the roll, pitch and yaw modes
    of `modal-control`, reduce.
    """
    error = np.zeros(MOTION_DIMENSIONS)
    error[:3] = goal.position - np.asarray(position, dtype=float)
    if goal.rotation is not None:
        error[3:] = pin.log3(goal.rotation @ np.asarray(rotation, dtype=float).T)
    return error


class Phase(StrEnum):
    """What the person is doing: no goal yet, deciding, switching, moving, or done."""

    IDLE = "idle"
    DECIDE = "decide"
    SWITCH = "switch"
    MOVE = "move"
    DONE = "done"


@dataclass(frozen=True, slots=True)
class PolicySettings:
    """Tolerances of "reached", and the person's timing."""

    position_tolerance: float = 0.02  # m, per base axis
    angle_tolerance: float = 0.1  # rad, per rotation-vector component
    #: Pause after something changes (a switch shows, the arm stops) before acting.
    reaction_s: float = 0.3
    #: How long the arm keeps going after the person lets go: they release this much early.
    anticipation_s: float = 0.25
    #: A switch that has not shown this long after the pulse ended is taken as missed.
    switch_timeout_s: float = 1.0
    #: The person aims to stop at this fraction of the tolerance.
    aim_fraction: float = 0.5

    def tolerances(self) -> Vector:
        return np.array([self.position_tolerance] * 3 + [self.angle_tolerance] * 3)


class ModalPolicy:
    """Deterministic: the same observations give the same intents."""

    def __init__(self, settings: PolicySettings | None = None) -> None:
        self.settings = settings or PolicySettings()
        self._tolerance = self.settings.tolerances()
        self._seen: tuple[str, int] | None = None  # the display as last observed
        self.goal: Goal | None = None
        self.phase = Phase.IDLE
        self.target: str | None = None  # the mode being switched to or moved in
        self.requested = 0  # hard actions asked for (intended switches)
        self.unintended = 0  # switches shown that were not asked for
        self.missed = 0  # hard actions asked for that never showed

    def set_goal(self, goal: Goal, t: float) -> None:
        """Start on a new goal: counters restart, the display as last seen is kept."""
        self.goal = goal
        self.phase = Phase.DECIDE
        self.target = None
        self.requested = self.unintended = self.missed = 0
        self._ready_at = t + self.settings.reaction_s
        self._expected: str | None = None
        self._deadline = 0.0
        self._direction = 0
        self._last: tuple[float, float] | None = None  # (t, distance to go) while moving
        self._rate = 0.0

    @property
    def reached(self) -> bool:
        """Every dimension was within tolerance when the person last looked."""
        return self.phase is Phase.DONE

    def error(self, position: Vector, rotation: Vector) -> Vector:
        """What is left to go to the current goal (see `pose_error`)."""
        assert self.goal is not None
        return pose_error(self.goal, position, rotation)

    def step(
        self,
        t: float,
        display: tuple[str, int],
        position: Vector,
        rotation: Vector,
        busy: bool = False,
    ) -> SipPuff:
        """One 1/120 s decision from the mode display, the tool pose and the pulse state."""
        mode, _ = display
        switched, expected = self._observe(display)
        if self.phase in (Phase.IDLE, Phase.DONE):
            return SipPuff.NULL
        if switched and not expected:
            self.target = None  # re-plan from the mode the display shows
        error = self.error(position, rotation)
        if self.phase is Phase.SWITCH:
            if busy:
                self._deadline = t + self.settings.switch_timeout_s
            elif not switched and t >= self._deadline:
                self.missed += 1  # the pulse did not register: decide again
                self._pause(t)
            if switched:
                self._pause(t)
            return SipPuff.NULL
        if self.phase is Phase.MOVE:
            if switched or self._arriving(t, error):
                self._pause(t)
                self.target = None  # this dimension is done: pick again
                return SipPuff.NULL
            return SipPuff.SOFT_PUFF if self._direction > 0 else SipPuff.SOFT_SIP
        if switched:
            self._ready_at = t + self.settings.reaction_s
        if busy or t < self._ready_at:
            return SipPuff.NULL
        return self._decide(t, mode, error)

    # -- decisions -------------------------------------------------------------

    def _decide(self, t: float, mode: str, error: Vector) -> SipPuff:
        scaled = np.abs(error) / self._tolerance
        if np.all(scaled <= 1.0):
            self.phase, self.target = Phase.DONE, None
            return SipPuff.NULL
        if self.target is None or scaled[MODES.index(self.target)] <= 1.0:
            self.target = MODES[int(np.argmax(scaled))]
        if mode == self.target:
            dim = MODES.index(mode)
            self.phase = Phase.MOVE
            self._direction = 1 if error[dim] > 0 else -1
            self._last, self._rate = None, 0.0
            return SipPuff.SOFT_PUFF if self._direction > 0 else SipPuff.SOFT_SIP
        step = shorter_way(mode, self.target)
        self.phase = Phase.SWITCH
        self._expected = MODES[(MODES.index(mode) + step) % len(MODES)]
        self._deadline = t + self.settings.switch_timeout_s
        self.requested += 1
        return SipPuff.HARD_PUFF if step > 0 else SipPuff.HARD_SIP

    def _arriving(self, t: float, error: Vector) -> bool:
        """Time to let go: the distance left, less what the release lag adds, is small."""
        assert self.target is not None
        dim = MODES.index(self.target)
        to_go = float(error[dim]) * self._direction
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            speed = (self._last[1] - to_go) / dt
            self._rate += (speed - self._rate) * dt / (_RATE_TAU_S + dt)
        self._last = (t, to_go)
        coast = max(self._rate, 0.0) * self.settings.anticipation_s
        return to_go - coast <= self.settings.aim_fraction * self._tolerance[dim]

    def _pause(self, t: float) -> None:
        self.phase = Phase.DECIDE
        self._ready_at = t + self.settings.reaction_s

    def _observe(self, display: tuple[str, int]) -> tuple[bool, bool]:
        """(the display switched since the last step, it showed the expected switch)."""
        mode, count = display
        seen, self._seen = self._seen, (mode, count)
        if seen is None or count < seen[1] or (count == seen[1] and mode == seen[0]):
            return False, False  # first look, or the filter restarted its count
        shown = max(count - seen[1], 1)
        expected = self.phase is Phase.SWITCH and mode == self._expected
        self.unintended += shown - int(expected)
        return True, expected


def shorter_way(current: str, target: str) -> int:
    """+1 (next, hard puff) or -1 (previous, hard sip); ties go forward."""
    n = len(MODES)
    forward = (MODES.index(target) - MODES.index(current)) % n
    return 1 if forward <= n - forward else -1
