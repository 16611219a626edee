"""The values that flow between interfaces, filters and arms.

Every message carries `t`, the `assistio.clock.now()` second at which it was produced,
so the safety stage can tell a fresh command from a stale one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

Vector = npt.NDArray[np.float64]


def is_fresh(t: float, now: float, max_age: float) -> bool:
    """Whether a message stamped `t` may still be acted on at `now`: a finite stamp, not in
    the future (a wall-clock stamp is far ahead of the monotonic clock) and not too old."""
    return math.isfinite(t) and 0.0 <= now - t <= max_age


@dataclass(frozen=True, slots=True)
class Pose:
    """A position (m) and a unit quaternion (x, y, z, w) in the device's base frame."""

    position: Vector
    orientation: Vector

    def to_json(self) -> dict[str, Any]:
        return {"position": self.position, "orientation": self.orientation}


@dataclass(frozen=True, slots=True)
class TrackedPose:
    """A tracked device's pose (e.g. a VR controller) with its velocity and validity.

    `valid` is False while tracking is lost: the pose is then the last known one and must
    not be followed; the safety stage stops the arm on it.
    """

    t: float
    pose: Pose
    valid: bool = True
    linear_velocity: Vector | None = None  # m/s, in the same frame as the pose
    angular_velocity: Vector | None = None  # rad/s

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            **self.pose.to_json(),
            "valid": self.valid,
            "linear_velocity": self.linear_velocity,
            "angular_velocity": self.angular_velocity,
        }


@dataclass(frozen=True, slots=True)
class InterfaceSample:
    """One reading of an interface: raw channels (ρ), buttons and an optional tracked pose."""

    t: float
    seq: int
    channels: Vector
    buttons: tuple[bool, ...] = ()
    pose: TrackedPose | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "seq": self.seq,
            "channels": self.channels,
            "buttons": list(self.buttons),
            "pose": self.pose.to_json() if self.pose else None,
        }


class SipPuff(StrEnum):
    """The five interface-level actions of a sip/puff interface."""

    HARD_SIP = "hard-sip"
    SOFT_SIP = "soft-sip"
    NULL = "null"
    SOFT_PUFF = "soft-puff"
    HARD_PUFF = "hard-puff"


@dataclass(frozen=True, slots=True)
class InterfaceAction:
    """What the person did with the interface, as a discrete label (e.g. a `SipPuff`)."""

    t: float
    label: str

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "label": str(self.label)}


@dataclass(frozen=True, slots=True)
class Twist:
    """A Cartesian velocity [vx vy vz wx wy wz] of the tool point, in the arm's base frame."""

    t: float
    values: Vector

    @property
    def linear(self) -> Vector:
        return self.values[:3]

    @property
    def angular(self) -> Vector:
        return self.values[3:]

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "values": self.values}


JointMode = Literal["velocity", "position"]


@dataclass(frozen=True, slots=True)
class JointCommand:
    """Joint velocities (rad/s) or joint positions (rad), one per arm joint."""

    t: float
    values: Vector
    mode: JointMode = "velocity"

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "mode": self.mode, "values": self.values}


@dataclass(frozen=True, slots=True)
class ImpedanceCommand:
    """A Cartesian (6) or joint (n) impedance: setpoint, stiffness and damping."""

    t: float
    setpoint: Vector
    stiffness: Vector
    damping: Vector
    space: Literal["cartesian", "joint"] = "cartesian"

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "space": self.space,
            "setpoint": self.setpoint,
            "stiffness": self.stiffness,
            "damping": self.damping,
        }


@dataclass(frozen=True, slots=True)
class GripperCommand:
    """Gripper opening velocity, in fractions of the full opening per second (+ opens)."""

    t: float
    velocity: float

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "velocity": self.velocity}


@dataclass(frozen=True, slots=True)
class Wrench:
    """A force (N) and torque (N m), [fx fy fz tx ty tz], acting at the named frame.

    Hands-on guidance and external-force estimates (the LWR4+'s estExtTcpFT) both use it;
    the frame name says where, e.g. the arm's tool frame, expressed in its base frame.
    """

    t: float
    values: Vector
    frame: str

    @property
    def force(self) -> Vector:
        return self.values[:3]

    @property
    def torque(self) -> Vector:
        return self.values[3:]

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "frame": self.frame, "values": self.values}


SensorKind = Literal["proximity", "contact"]


@dataclass(frozen=True, slots=True)
class SensorArray:
    """One named array of sensors: proximity distances (m) or on/off contact taxels (0/1).

    A proximity sensor that sees nothing reports its range, so every value is finite.
    """

    t: float
    kind: SensorKind
    names: tuple[str, ...]
    values: Vector
    ranges: Vector | None = None  # proximity only: each sensor's maximum distance (m)

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "kind": self.kind,
            "names": list(self.names),
            "values": self.values,
            "ranges": self.ranges,
        }


#: The sensor arrays of one tick, by array name.
Sensors = Mapping[str, SensorArray]


def sensors_to_json(sensors: Sensors) -> dict[str, Any]:
    return {name: array.to_json() for name, array in sensors.items()}


@dataclass(frozen=True, slots=True)
class WorldObject:
    """An object the arm must know about: a primitive shape at a pose in the arm base frame.

    `shape` is "box" (size: full edges x, y, z), "sphere" (size: radius), "cylinder"
    (size: radius, length along z) or "plane" (size: normal x, y, z and offset: the solid
    half-space normal·p <= offset in the object's frame).
    """

    name: str
    shape: Literal["box", "sphere", "cylinder", "plane"]
    size: tuple[float, ...]
    pose: Pose

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "shape": self.shape, "size": list(self.size),
                **self.pose.to_json()}  # fmt: skip


@dataclass(frozen=True, slots=True)
class Goal:
    """A place the person may be reaching for (shared autonomy infers which)."""

    name: str
    pose: Pose

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, **self.pose.to_json()}


@dataclass(frozen=True, slots=True)
class World:
    """What a tick knows of the surroundings: candidate goals and objects to avoid."""

    t: float
    goals: tuple[Goal, ...] = ()
    objects: tuple[WorldObject, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "goals": [g.to_json() for g in self.goals],
            "objects": [o.to_json() for o in self.objects],
        }


@dataclass(frozen=True, slots=True)
class ArmState:
    """What an arm measured: joints, torques, external wrench, sensors and gripper when known."""

    t: float
    q: Vector
    dq: Vector
    tau: Vector | None = None
    wrench: Wrench | None = None
    gripper: float | None = None
    faults: tuple[str, ...] = ()
    sensors: Sensors = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "q": self.q,
            "dq": self.dq,
            "tau": self.tau,
            "wrench": self.wrench.to_json() if self.wrench is not None else None,
            "gripper": self.gripper,
            "faults": list(self.faults),
            "sensors": sensors_to_json(self.sensors) if self.sensors else None,
        }


@dataclass(slots=True)
class ArmCommand:
    """Everything one tick asks of the arm; unset parts are left as they are."""

    twist: Twist | None = None
    joint: JointCommand | None = None
    impedance: ImpedanceCommand | None = None
    gripper: GripperCommand | None = None
    stop: bool = False
    reasons: list[str] = field(default_factory=list)

    @classmethod
    def stop_now(cls, t: float, dof: int, reason: str) -> ArmCommand:
        """Zero joint velocity and a still gripper: what every arm does safely."""
        return cls(
            joint=JointCommand(t, np.zeros(dof)),
            gripper=GripperCommand(t, 0.0),
            stop=True,
            reasons=[reason],
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "twist": self.twist.to_json() if self.twist else None,
            "joint": self.joint.to_json() if self.joint else None,
            "impedance": self.impedance.to_json() if self.impedance else None,
            "gripper": self.gripper.to_json() if self.gripper else None,
            "stop": self.stop,
            "reasons": self.reasons,
        }


__all__ = [
    "ArmCommand",
    "ArmState",
    "Goal",
    "GripperCommand",
    "ImpedanceCommand",
    "InterfaceAction",
    "InterfaceSample",
    "JointCommand",
    "Pose",
    "SensorArray",
    "Sensors",
    "SipPuff",
    "TrackedPose",
    "Twist",
    "Vector",
    "World",
    "WorldObject",
    "Wrench",
    "is_fresh",
]
