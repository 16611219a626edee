"""The values that flow between interfaces, filters and arms.

Every message carries `t`, the `assistio.clock.now()` second at which it was produced,
so the safety stage can tell a fresh command from a stale one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

Vector = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Pose:
    """A position (m) and a unit quaternion (x, y, z, w) in the device's base frame."""

    position: Vector
    orientation: Vector

    def to_json(self) -> dict[str, Any]:
        return {"position": self.position, "orientation": self.orientation}


@dataclass(frozen=True, slots=True)
class InterfaceSample:
    """One reading of an interface: raw channels (ρ), buttons and an optional tracked pose."""

    t: float
    seq: int
    channels: Vector
    buttons: tuple[bool, ...] = ()
    pose: Pose | None = None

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
class ArmState:
    """What an arm measured: joints, torques, external wrench and gripper when known."""

    t: float
    q: Vector
    dq: Vector
    tau: Vector | None = None
    wrench: Vector | None = None
    gripper: float | None = None
    faults: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "q": self.q,
            "dq": self.dq,
            "tau": self.tau,
            "wrench": self.wrench,
            "gripper": self.gripper,
            "faults": list(self.faults),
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
    "GripperCommand",
    "ImpedanceCommand",
    "InterfaceAction",
    "InterfaceSample",
    "JointCommand",
    "Pose",
    "SipPuff",
    "Twist",
    "Vector",
]
