"""How a simulated sip/puff operator does the ADL shelf task (paper Fig. 6) as subtasks.

Participants were coached to do the task as a sequence of subtasks: enter the upper
shelf, grasp and lift the cup, take it out, flip it right side up, put it in the
lower-left compartment, open the gripper. `plan` turns a scene into that sequence, each
step a goal pose (or gripper opening) with its own tolerances, derived from the scene's
cup and regions rather than from numbers of one layout. `AdlPolicy` hands the steps one
by one to a `ModalPolicy`, which already knows how a person reaches a goal through the
modal interface; a gripper goal is the seventh mode's "position" (`GripperPolicy`), so
switching to the gripper mode and holding a soft sip is the same behaviour as any other
mode. A grasp that closes on nothing is re-tried.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

import numpy as np
import pinocchio as pin

from assistio.filters.modal_control import MODES
from assistio.messages import SipPuff, Vector
from assistio.scene import Box, Cylinder, Region, Scene, SceneObject, Sphere
from assistio_sims.operators.modal_policy import Goal, ModalPolicy, Phase, PolicySettings

_UP = np.array([0.0, 0.0, 1.0])
_GRIPPER = MODES.index("gripper")


class Subtask(StrEnum):
    """The coached subtasks, in order (`reopen` only after a grasp that missed)."""

    APPROACH_UPPER = "approach-upper"
    ENTER_UPPER = "enter-upper"
    GRASP = "grasp"
    LIFT = "lift"
    WITHDRAW = "withdraw"
    FLIP_HALF = "flip-half"
    FLIP = "flip"
    ACROSS = "across"
    APPROACH_LOWER = "approach-lower"
    ENTER_LOWER = "enter-lower"
    LOWER = "lower"
    RELEASE = "release"
    RETREAT = "retreat"
    REOPEN = "reopen"


@dataclass(frozen=True, slots=True)
class Step:
    """One subtask: a tool pose goal, or (`opening` set) a gripper opening to reach."""

    subtask: Subtask
    goal: Goal | None = None
    opening: float | None = None  # 0 closed .. 1 open
    position_tolerance: float = 0.02  # m, per base axis
    angle_tolerance: float = 0.1  # rad, per rotation-vector component
    opening_tolerance: float = 0.1

    def __post_init__(self) -> None:
        if (self.goal is None) == (self.opening is None):
            raise ValueError(f"{self.subtask}: give a goal pose or a gripper opening, not both")


@dataclass(frozen=True, slots=True)
class PlanSettings:
    """Clearances of the plan (m), chosen for the Jaco's hand and a cup-sized object."""

    #: In front of a compartment's open face before going in (and when coming out).
    approach_clearance: float = 0.10
    #: Where the hand turns the object over: far enough out that nothing touches.
    withdraw_clearance: float = 0.15
    #: The object's bottom lifted this far off its floor before carrying it.
    lift: float = 0.04
    #: The object's bottom this high above the target floor when entering, then when let go.
    enter_height: float = 0.04
    release_height: float = 0.015
    #: Precision of entering and of the heights that keep the object off the boards.
    fine_tolerance: float = 0.01


def hand_rotation(into: Vector, *, flipped: bool = False) -> Vector:
    """The tool pointing along `into`, fingers closing horizontally, back of the hand up.

    Tool y points down, so a held upright cylinder's axis is the tool's y axis and a half
    turn about the tool's own axis (`flipped`) turns it over.
    """
    z = np.asarray(into, dtype=float) / np.linalg.norm(into)
    y = -_UP if not flipped else _UP
    y = y - np.dot(y, z) * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def _about_tool_axis(rotation: Vector, angle: float) -> Vector:
    """`rotation` turned by `angle` about its own z axis (the hand's roll)."""
    turn = pin.rpy.rpyToMatrix(0.0, 0.0, angle)
    return np.asarray(rotation @ turn)


def _half_height(obj: SceneObject) -> float:
    if isinstance(obj, Cylinder):
        return obj.length / 2.0
    if isinstance(obj, Box):
        return obj.size[2] / 2.0
    if isinstance(obj, Sphere):
        return obj.radius
    raise ValueError(f"{obj.name!r}: cannot carry a {obj.shape}")


@dataclass(frozen=True, slots=True)
class Compartment:
    """A region seen from the arm: its open face, the way in, and its floor."""

    region: Region

    @property
    def into(self) -> Vector:
        """The direction into the compartment: the region's own +x axis."""
        return np.asarray(self.region.placement().rotation[:, 0])

    def depth(self, point: Vector) -> float:
        """How far `point` lies inside the open face (negative: in front of it)."""
        placement = self.region.placement()
        front = placement.act(np.array([-self.region.size[0] / 2.0, 0.0, 0.0]))
        return float(np.dot(np.asarray(point) - front, self.into))

    def in_front(self, point: Vector, clearance: float) -> Vector:
        """`point` moved straight out of the compartment to `clearance` before its face."""
        return np.asarray(point) - self.into * (self.depth(point) + clearance)

    @property
    def floor(self) -> float:
        placement = self.region.placement()
        return float(placement.act(np.array([0.0, 0.0, -self.region.size[2] / 2.0]))[2])

    @property
    def centre(self) -> Vector:
        return np.asarray(self.region.placement().translation)


def source_region(scene: Scene, obj: str) -> Region:
    """The smallest region that holds `obj` where it starts."""
    position = scene.get(obj).placement().translation
    holding = [r for r in scene.regions if r.contains(position)]
    if not holding:
        raise ValueError(f"scene {scene.name!r}: no region contains {obj!r}")
    return min(holding, key=lambda r: float(np.prod(r.size)))


def plan(
    scene: Scene,
    *,
    obj: str = "cup",
    target: str = "lower_left",
    settings: PlanSettings | None = None,
) -> list[Step]:
    """The ADL task as subtasks, every goal derived from the scene.

    The hand grasps the object at its centre (the grasp point of `grasp`), from the
    front of the compartment it stands in; it carries it `lift` above the floor, turns
    it over in front of the shelf, moves across in front of the target compartment, goes
    down and in, and lets it go just above the compartment's floor.
    """
    s = settings or PlanSettings()
    thing = scene.get(obj)
    upper = Compartment(source_region(scene, obj))
    lower = Compartment(scene.region(target))
    cup = np.asarray(thing.placement().translation, dtype=float)
    half = _half_height(thing)
    carry = hand_rotation(upper.into)
    flipped = _about_tool_axis(carry, np.pi)
    half_turn = _about_tool_axis(carry, np.pi / 2.0)
    lifted = cup + _UP * s.lift
    out = upper.in_front(lifted, s.withdraw_clearance)
    entered = lower.centre.copy()
    entered[2] = lower.floor + half + s.enter_height
    placed = entered.copy()
    placed[2] = lower.floor + half + s.release_height
    before_lower = lower.in_front(entered, s.approach_clearance)
    # Across at carrying height first: going down in front of a divider risks hitting it,
    # and the elbow, near its limit low down, pushes the hand forward.
    across = before_lower.copy()
    across[2] = out[2]
    fine = s.fine_tolerance

    def pose(subtask: Subtask, at: Vector, rotation: Vector, **tolerances: float) -> Step:
        return Step(subtask, Goal(np.asarray(at, dtype=float), rotation), **tolerances)

    return [
        pose(Subtask.APPROACH_UPPER, upper.in_front(cup, s.approach_clearance), carry),
        pose(Subtask.ENTER_UPPER, cup, carry, position_tolerance=fine),
        Step(Subtask.GRASP, opening=0.0),
        pose(Subtask.LIFT, lifted, carry, position_tolerance=fine),
        pose(Subtask.WITHDRAW, out, carry),
        pose(Subtask.FLIP_HALF, out, half_turn, angle_tolerance=0.2),
        pose(Subtask.FLIP, out, flipped),
        pose(Subtask.ACROSS, across, flipped),
        pose(Subtask.APPROACH_LOWER, before_lower, flipped),
        pose(Subtask.ENTER_LOWER, entered, flipped, position_tolerance=1.5 * fine),
        pose(Subtask.LOWER, placed, flipped, position_tolerance=fine),
        Step(Subtask.RELEASE, opening=1.0),
        pose(Subtask.RETREAT, before_lower, flipped, position_tolerance=0.03),
    ]


@dataclass(frozen=True)
class GripperSettings(PolicySettings):
    """`PolicySettings` with a seventh tolerance: the gripper opening's."""

    opening_tolerance: float = 0.1

    def tolerances(self) -> Vector:
        return np.append(PolicySettings.tolerances(self), self.opening_tolerance)


class GripperPolicy(ModalPolicy):
    """A `ModalPolicy` whose only dimension left is the gripper mode's opening.

    Switching to the gripper mode, holding a soft sip (close) or puff (open), letting go
    early and re-planning after an unintended switch are then the person's usual habits.
    Set `opening` to what the world shows before each `step`.
    """

    def __init__(self, settings: GripperSettings, target: float) -> None:
        super().__init__(settings)
        self.target_opening = float(target)
        self.opening = 1.0

    def error(self, position: Vector, rotation: Vector) -> Vector:
        error = np.zeros(len(MODES))
        error[_GRIPPER] = self.target_opening - self.opening
        return error


@dataclass(slots=True)
class SubtaskRecord:
    """How one attempt at a subtask went; `time_s` from starting on it to its end."""

    subtask: Subtask
    attempt: int
    started_s: float
    time_s: float = 0.0
    reached: bool = False
    intended_switches: int = 0
    unintended_switches: int = 0
    missed_switches: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "subtask": str(self.subtask),
            "attempt": self.attempt,
            "started_s": self.started_s,
            "time_s": self.time_s,
            "reached": self.reached,
            "intended_switches": self.intended_switches,
            "unintended_switches": self.unintended_switches,
            "missed_switches": self.missed_switches,
        }


@dataclass(frozen=True, slots=True)
class Observation:
    """What the person sees each 1/120 s: the mode display, the hand and the gripper."""

    display: tuple[str, int]
    position: Vector
    rotation: Vector
    opening: float
    held: bool
    busy: bool = False  # a pulse of theirs is still under way


class AdlPolicy:
    """Runs the subtasks in turn; deterministic, like the `ModalPolicy` it drives."""

    def __init__(
        self,
        steps: list[Step],
        settings: PolicySettings | None = None,
        *,
        grasp_attempts: int = 3,
    ) -> None:
        if not steps:
            raise ValueError("the plan has no steps")
        self.settings = settings or PolicySettings()
        self.grasp_attempts = grasp_attempts
        self._plan = list(steps)
        self._queue = list(steps)
        self._grasp = next((s for s in steps if s.subtask is Subtask.GRASP), None)
        self._enter = next((s for s in steps if s.subtask is Subtask.ENTER_UPPER), None)
        self.records: list[SubtaskRecord] = []
        self.attempts: dict[Subtask, int] = {}
        self.stopped = ""  # why the person stopped before the end of the plan
        self._policy: ModalPolicy | None = None
        self._last_display: tuple[str, int] | None = None

    @property
    def current(self) -> Step | None:
        return self._queue[0] if self._queue and not self.stopped else None

    @property
    def done(self) -> bool:
        """Every subtask is done, or the person gave up."""
        return self.current is None

    @property
    def policy(self) -> ModalPolicy | None:
        return self._policy

    @property
    def intended_switches(self) -> int:
        return sum(r.intended_switches for r in self.records)

    @property
    def unintended_switches(self) -> int:
        return sum(r.unintended_switches for r in self.records)

    def step(self, t: float, seen: Observation) -> SipPuff:
        """One 1/120 s decision."""
        step = self.current
        if step is None:
            return SipPuff.NULL
        if self._policy is None:
            self._begin(t, step, seen)
        policy = self._policy
        assert policy is not None
        if isinstance(policy, GripperPolicy):
            policy.opening = seen.opening
        intent = policy.step(t, seen.display, seen.position, seen.rotation, seen.busy)
        self._last_display = seen.display
        self._tally()
        if policy.phase is Phase.DONE:
            self._end(t, seen)
            return SipPuff.NULL
        return intent

    def _begin(self, t: float, step: Step, seen: Observation) -> None:
        """A new `ModalPolicy` for this subtask's tolerances, shown the display as last seen."""
        timing = replace(
            self.settings,
            position_tolerance=step.position_tolerance,
            angle_tolerance=step.angle_tolerance,
        )
        policy: ModalPolicy
        if step.opening is not None:
            policy = GripperPolicy(
                GripperSettings(**_fields(timing), opening_tolerance=step.opening_tolerance),
                step.opening,
            )
            policy.opening = seen.opening
        else:
            policy = ModalPolicy(timing)
        if self._last_display is not None:  # idle: it only looks, so switches are not lost
            policy.step(t, self._last_display, seen.position, seen.rotation)
        goal = step.goal if step.goal is not None else Goal(np.asarray(seen.position))
        policy.set_goal(goal, t)
        self._policy = policy
        attempt = self.attempts[step.subtask] = self.attempts.get(step.subtask, 0) + 1
        self.records.append(SubtaskRecord(step.subtask, attempt, t))

    def _tally(self) -> None:
        assert self._policy is not None
        record = self.records[-1]
        record.intended_switches = self._policy.requested
        record.unintended_switches = self._policy.unintended
        record.missed_switches = self._policy.missed

    def _end(self, t: float, seen: Observation) -> None:
        record = self.records[-1]
        record.time_s = t - record.started_s
        step = self._queue.pop(0)
        self._policy = None
        record.reached = True
        if step.subtask is Subtask.GRASP and not seen.held:
            record.reached = False
            if self.attempts[Subtask.GRASP] >= self.grasp_attempts:
                self.stopped = f"grasp missed {self.attempts[Subtask.GRASP]} times"
                return
            retry = [Step(Subtask.REOPEN, opening=1.0)]
            retry += [s for s in (self._enter, self._grasp) if s is not None]
            self._queue[:0] = retry

    def abandon(self, t: float, reason: str, *, reached: bool = False) -> None:
        """Stop where they are (the trial ended, or the cup fell); `reached`: the subtask
        under way counts as done (the trial was judged as the gripper opened)."""
        if self.records and self._policy is not None:
            self.records[-1].time_s = t - self.records[-1].started_s
            self.records[-1].reached = reached
        self._policy = None
        self.stopped = self.stopped or reason

    def summary(self) -> dict[str, Any]:
        step = self.current
        policy = self._policy
        return {
            "subtask": str(step.subtask) if step is not None else "done",
            "subtasks_done": sum(r.reached for r in self.records),
            "phase": str(policy.phase) if policy is not None else "idle",
            "target": policy.target if policy is not None else None,
            "intended_switches": self.intended_switches,
            "unintended_switches": self.unintended_switches,
            "stopped": self.stopped,
        }


def _fields(settings: PolicySettings) -> dict[str, Any]:
    return {name: getattr(settings, name) for name in PolicySettings.__dataclass_fields__}


__all__ = [
    "AdlPolicy",
    "Compartment",
    "GripperPolicy",
    "GripperSettings",
    "Observation",
    "PlanSettings",
    "Step",
    "Subtask",
    "SubtaskRecord",
    "hand_rotation",
    "plan",
    "source_region",
]
