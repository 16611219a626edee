"""The Kinova Gen2 SDK's C types and constants, as the emulator's side of the seam sees them.

Written from the SDK's public documentation (the headers shipped with Kinova's SDK and
kinova-ros): field names and order, enum values and error codes. The driver declares
its own copy; both must match the real SDK, not each other. What public sources do not
settle is marked "unverified" where it is used.
"""

from __future__ import annotations

import ctypes
from enum import IntEnum

__all__ = [
    "ACTUATORS",
    "DEVICE_TYPE_SPHERICAL_7DOF",
    "FINGERS",
    "MAX_KINOVA_DEVICE",
    "SERIAL_LENGTH",
    "AngularInfo",
    "AngularPosition",
    "CartesianInfo",
    "CartesianPosition",
    "ControlType",
    "FingersPosition",
    "HandMode",
    "KinovaDevice",
    "Limitation",
    "PositionType",
    "Result",
    "TrajectoryFIFO",
    "TrajectoryPoint",
    "UserPosition",
    "actuators",
    "cartesian",
    "fill",
    "fingers",
]

ACTUATORS = 7
FINGERS = 3
SERIAL_LENGTH = 20
MAX_KINOVA_DEVICE = 20
#: eRobotType_Spherical_7DOF_Service: the j2s7s300.
DEVICE_TYPE_SPHERICAL_7DOF = 8


class Result(IntEnum):
    """Return codes (Kinova.API.USBCommLayerUbuntu.h / USBCommandLayerUbuntu.h values)."""

    NO_ERROR_KINOVA = 1
    UNKNOWN_ERROR = 666
    ERROR_NO_DEVICE_FOUND = 1015
    ERROR_OPERATION_INCOMPLETED = 1016
    ERROR_FUNCTION_NOT_ACCESSIBLE = 1021
    ERROR_LOAD_COMM_DLL = 2002
    ERROR_INVALID_PARAM = 2100
    ERROR_API_NOT_INITIALIZED = 2101
    ERROR_NACK_RECEIVED = 9999


class PositionType(IntEnum):
    """POSITION_TYPE values a trajectory point can carry."""

    NOMOVEMENT_POSITION = 0
    CARTESIAN_POSITION = 1
    ANGULAR_POSITION = 2
    CARTESIAN_VELOCITY = 7
    ANGULAR_VELOCITY = 8
    TIME_DELAY = 12


class HandMode(IntEnum):
    HAND_NOMOVEMENT = 0
    POSITION_MODE = 1
    VELOCITY_MODE = 2


class ControlType(IntEnum):
    """CONTROL_TYPE, as GetControlType reports it."""

    CARTESIAN = 0
    ANGULAR = 1


class CartesianInfo(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("X", "Y", "Z", "ThetaX", "ThetaY", "ThetaZ")]


class AngularInfo(ctypes.Structure):
    _fields_ = [(f"Actuator{i}", ctypes.c_float) for i in range(1, ACTUATORS + 1)]


class FingersPosition(ctypes.Structure):
    _fields_ = [(f"Finger{i}", ctypes.c_float) for i in range(1, FINGERS + 1)]


class AngularPosition(ctypes.Structure):
    _fields_ = [("Actuators", AngularInfo), ("Fingers", FingersPosition)]


class CartesianPosition(ctypes.Structure):
    _fields_ = [("Coordinates", CartesianInfo), ("Fingers", FingersPosition)]


class Limitation(ctypes.Structure):
    _fields_ = [
        (f"{kind}Parameter{i}", ctypes.c_float)
        for kind in ("speed", "force", "acceleration")
        for i in (1, 2, 3)
    ]


class UserPosition(ctypes.Structure):
    _fields_ = [
        ("Type", ctypes.c_int),  # POSITION_TYPE: a C++ enum, int-sized
        ("Delay", ctypes.c_float),
        ("CartesianPosition", CartesianInfo),
        ("Actuators", AngularInfo),
        ("HandMode", ctypes.c_int),  # HAND_MODE
        ("Fingers", FingersPosition),
    ]


class TrajectoryPoint(ctypes.Structure):
    _fields_ = [
        ("Position", UserPosition),
        ("LimitationsActive", ctypes.c_int),
        ("SynchroType", ctypes.c_int),
        ("Limitations", Limitation),
    ]


class TrajectoryFIFO(ctypes.Structure):
    _fields_ = [
        ("TrajectoryCount", ctypes.c_uint),
        ("UsedPercentage", ctypes.c_float),
        ("MaxSize", ctypes.c_uint),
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


def actuators(info: AngularInfo) -> list[float]:
    return [float(getattr(info, f"Actuator{i}")) for i in range(1, ACTUATORS + 1)]


def fingers(info: FingersPosition) -> list[float]:
    return [float(getattr(info, f"Finger{i}")) for i in range(1, FINGERS + 1)]


def cartesian(info: CartesianInfo) -> list[float]:
    return [float(getattr(info, name)) for name, _ in CartesianInfo._fields_]


def fill(struct: ctypes.Structure, values: list[float]) -> None:
    """Write values into a flat float structure in field order (missing ones become 0)."""
    for i, (name, _) in enumerate(struct._fields_):
        setattr(struct, name, values[i] if i < len(values) else 0.0)
