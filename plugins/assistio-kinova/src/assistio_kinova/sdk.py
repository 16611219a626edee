"""The Kinova Gen2 SDK's C API as ctypes: structures, enums and function prototypes.

Written from Kinova's public API documentation (KinovaTypes, the USB command layer).
Every structure is plain 4-byte fields, so the ctypes layout has no padding and
matches the C one on every platform the SDK ships for. `load()` gives a library
with the prototypes set, so a wrong argument fails in Python, never in C.
"""

from __future__ import annotations

import ctypes
from enum import IntEnum
from typing import Any

__all__ = [
    "DEFAULT_LIBRARY",
    "MAX_KINOVA_DEVICE",
    "PROTOTYPES",
    "AngularInfo",
    "AngularPosition",
    "CartesianInfo",
    "CartesianPosition",
    "FingersPosition",
    "HandMode",
    "KinovaDevice",
    "Limitation",
    "PositionType",
    "TrajectoryPoint",
    "UserPosition",
    "load",
]

#: The USB command layer of the Linux SDK; dlopen searches LD_LIBRARY_PATH and the ld cache.
DEFAULT_LIBRARY = "Kinova.API.USBCommandLayerUbuntu.so"
#: GetDevices fills an array of this many devices.
MAX_KINOVA_DEVICE = 20
SERIAL_LENGTH = 20


class PositionType(IntEnum):
    """POSITION_TYPE: what UserPosition holds (positions, velocities or a pause)."""

    CARTESIAN_POSITION = 1
    ANGULAR_POSITION = 2
    CARTESIAN_VELOCITY = 7
    ANGULAR_VELOCITY = 8
    TIME_DELAY = 12


class HandMode(IntEnum):
    """HAND_MODE: how UserPosition.Fingers is read."""

    HAND_NOMOVEMENT = 0
    POSITION_MODE = 1
    VELOCITY_MODE = 2


class CartesianInfo(ctypes.Structure):
    """Tool position (m) and Euler angles (rad), or their velocities (m/s, rad/s)."""

    _fields_ = [(name, ctypes.c_float) for name in ("X", "Y", "Z", "ThetaX", "ThetaY", "ThetaZ")]


class AngularInfo(ctypes.Structure):
    """One value per actuator: degrees, deg/s, N·m or A depending on the call."""

    _fields_ = [(f"Actuator{i}", ctypes.c_float) for i in range(1, 8)]


class FingersPosition(ctypes.Structure):
    """Finger positions (0 open, about 6400 closed) or their velocities."""

    _fields_ = [(f"Finger{i}", ctypes.c_float) for i in range(1, 4)]


class AngularPosition(ctypes.Structure):
    _fields_ = [("Actuators", AngularInfo), ("Fingers", FingersPosition)]


class CartesianPosition(ctypes.Structure):
    _fields_ = [("Coordinates", CartesianInfo), ("Fingers", FingersPosition)]


class UserPosition(ctypes.Structure):
    _fields_ = [
        ("Type", ctypes.c_int),  # PositionType
        ("Delay", ctypes.c_float),  # s, for TIME_DELAY
        ("CartesianPosition", CartesianInfo),
        ("Actuators", AngularInfo),
        ("HandMode", ctypes.c_int),  # HandMode
        ("Fingers", FingersPosition),
    ]


class Limitation(ctypes.Structure):
    """Speed, force and acceleration limits, used when LimitationsActive is 1."""

    _fields_ = [
        (f"{kind}Parameter{i}", ctypes.c_float)
        for kind in ("speed", "force", "acceleration")
        for i in range(1, 4)
    ]


class TrajectoryPoint(ctypes.Structure):
    """One point of the controller's trajectory FIFO; passed to the SDK by value."""

    _fields_ = [
        ("Position", UserPosition),
        ("LimitationsActive", ctypes.c_int),
        ("SynchroType", ctypes.c_int),
        ("Limitations", Limitation),
    ]


class KinovaDevice(ctypes.Structure):
    _fields_ = [
        ("SerialNumber", ctypes.c_char * SERIAL_LENGTH),
        ("Model", ctypes.c_char * SERIAL_LENGTH),
        ("VersionMajor", ctypes.c_int),
        ("VersionMinor", ctypes.c_int),
        ("VersionRelease", ctypes.c_int),
        ("DeviceType", ctypes.c_int),
        ("DeviceID", ctypes.c_int),
    ]


DeviceList = KinovaDevice * MAX_KINOVA_DEVICE

#: Argument types of every function the driver calls; all return an int error code.
PROTOTYPES: dict[str, list[Any]] = {
    "InitAPI": [],
    "CloseAPI": [],
    "GetDevices": [DeviceList, ctypes.POINTER(ctypes.c_int)],
    "SetActiveDevice": [KinovaDevice],
    "StartControlAPI": [],
    "StopControlAPI": [],
    "SetAngularControl": [],
    "SetCartesianControl": [],
    "MoveHome": [],
    "InitFingers": [],
    "SendBasicTrajectory": [TrajectoryPoint],
    "SendAdvanceTrajectory": [TrajectoryPoint],
    "EraseAllTrajectories": [],
    "GetAngularPosition": [ctypes.POINTER(AngularPosition)],
    "GetAngularVelocity": [ctypes.POINTER(AngularPosition)],
    "GetAngularForce": [ctypes.POINTER(AngularPosition)],
    "GetAngularCurrent": [ctypes.POINTER(AngularPosition)],
    "GetCartesianPosition": [ctypes.POINTER(CartesianPosition)],
}


def load(path: str) -> ctypes.CDLL:
    """Open the SDK library and set every prototype; raises OSError or AttributeError."""
    library = ctypes.CDLL(path)
    for name, argtypes in PROTOTYPES.items():
        function = getattr(library, name)
        function.argtypes = argtypes
        function.restype = ctypes.c_int
    return library
