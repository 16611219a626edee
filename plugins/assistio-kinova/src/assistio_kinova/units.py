"""Conversions between assistio's SI units and the SDK's.

The SDK speaks degrees and degrees/s for joints, m, m/s and rad, rad/s for the
Cartesian tool, and motor "units" for the fingers (0 open, `closed` shut). Values
cross the C API as float32, so each conversion is exact up to that rounding: a
float32 sent or read comes back as the same float32 after a round trip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistio.messages import Vector
from assistio_kinova.sdk import AngularInfo, CartesianInfo, FingersPosition

__all__ = [
    "CARTESIAN_FIELDS",
    "FingerScale",
    "angular_info",
    "cartesian_info",
    "degrees",
    "fingers",
    "radians",
    "values",
]

CARTESIAN_FIELDS = ("X", "Y", "Z", "ThetaX", "ThetaY", "ThetaZ")
ACTUATOR_FIELDS = tuple(f"Actuator{i}" for i in range(1, 8))
FINGER_FIELDS = ("Finger1", "Finger2", "Finger3")


def radians(deg: Vector) -> Vector:
    """SDK joint values (deg, deg/s) to assistio's (rad, rad/s)."""
    return np.deg2rad(np.asarray(deg, dtype=np.float64))


def degrees(rad: Vector) -> Vector:
    """assistio joint values (rad, rad/s) to the SDK's (deg, deg/s)."""
    return np.rad2deg(np.asarray(rad, dtype=np.float64))


def values(info: AngularInfo | CartesianInfo | FingersPosition) -> Vector:
    """The fields of an SDK structure, in declaration order, as float64."""
    return np.array([getattr(info, name) for name, _ in info._fields_], dtype=np.float64)


def angular_info(deg: Vector) -> AngularInfo:
    """Seven actuator values (deg or deg/s) as the SDK's AngularInfo."""
    deg = np.asarray(deg, dtype=np.float64)
    if deg.shape != (len(ACTUATOR_FIELDS),):
        raise ValueError(f"expected {len(ACTUATOR_FIELDS)} actuator values, got {deg.shape}")
    return AngularInfo(*deg.tolist())


def cartesian_info(v: Vector) -> CartesianInfo:
    """A twist [vx vy vz wx wy wz] (m/s, rad/s, the SDK's own units) as CartesianInfo."""
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (len(CARTESIAN_FIELDS),):
        raise ValueError(f"expected {len(CARTESIAN_FIELDS)} Cartesian values, got {v.shape}")
    return CartesianInfo(*v.tolist())


def fingers(value: float) -> FingersPosition:
    """The same value for all three fingers: the hand opens and closes as one gripper."""
    return FingersPosition(value, value, value)


@dataclass(frozen=True, slots=True)
class FingerScale:
    """Finger units <-> assistio's gripper opening (1 open, 0 closed) and its rate."""

    closed: float

    def opening(self, positions: Vector) -> float:
        """The mean finger position as an opening in [0, 1]."""
        closure = float(np.mean(np.asarray(positions, dtype=np.float64))) / self.closed
        return float(np.clip(1.0 - closure, 0.0, 1.0))

    def position(self, opening: float) -> float:
        """The finger position of an opening (inverse of `opening` inside [0, 1])."""
        return (1.0 - opening) * self.closed

    def velocity(self, opening_rate: float) -> float:
        """An opening rate (fractions/s, + opens) as a finger velocity (units/s, + closes)."""
        return -opening_rate * self.closed

    def opening_rate(self, velocity: float) -> float:
        """A finger velocity (units/s) as an opening rate (fractions/s)."""
        return -velocity / self.closed
