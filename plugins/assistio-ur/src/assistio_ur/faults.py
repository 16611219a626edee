"""UR robot and safety modes, and the errors that tell the operator what to do about them.

The stream (robot_mode, safety_mode) and the dashboard (`robotmode`, `safetystatus`)
report the same modes, as numbers and as names; both map to one error here.
"""

from __future__ import annotations

from enum import IntEnum

from assistio.errors import DeviceFault

__all__ = [
    "EmergencyStop",
    "LocalControl",
    "ProtectiveStop",
    "RobotMode",
    "RuntimeState",
    "SafetyMode",
    "mode_name",
    "safety_fault",
]


class RobotMode(IntEnum):
    NO_CONTROLLER = -1
    DISCONNECTED = 0
    CONFIRM_SAFETY = 1
    BOOTING = 2
    POWER_OFF = 3
    POWER_ON = 4
    IDLE = 5
    BACKDRIVE = 6
    RUNNING = 7
    UPDATING_FIRMWARE = 8


class SafetyMode(IntEnum):
    NORMAL = 1
    REDUCED = 2
    PROTECTIVE_STOP = 3
    RECOVERY = 4
    SAFEGUARD_STOP = 5
    SYSTEM_EMERGENCY_STOP = 6
    ROBOT_EMERGENCY_STOP = 7
    VIOLATION = 8
    FAULT = 9
    VALIDATE_JOINT_ID = 10
    UNDEFINED_SAFETY_MODE = 11
    AUTOMATIC_MODE_SAFEGUARD_STOP = 12
    SYSTEM_THREE_POSITION_ENABLING_STOP = 13


class RuntimeState(IntEnum):
    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


class ProtectiveStop(DeviceFault):
    """The controller stopped the arm (collision, limit); motion needs a manual unlock."""


class EmergencyStop(DeviceFault):
    """An emergency stop button is pressed."""


class LocalControl(DeviceFault):
    """The pendant is in local control, so the controller ignores external programs."""


_MOVING_ALLOWED = {SafetyMode.NORMAL, SafetyMode.REDUCED}


def mode_name(kind: type[IntEnum], value: int) -> str:
    """The name of a mode number, or the number when the controller is newer than this table."""
    try:
        return kind(value).name
    except ValueError:
        return f"{kind.__name__} {value}"


def safety_fault(mode: int | str, where: str) -> DeviceFault | None:
    """The error for a safety mode (number from the stream, name from the dashboard)."""
    try:
        safety = SafetyMode[mode] if isinstance(mode, str) else SafetyMode(mode)
    except (KeyError, ValueError):
        return DeviceFault(f"{where}: unknown safety mode {mode!r}")
    if safety in _MOVING_ALLOWED:
        return None
    if safety is SafetyMode.PROTECTIVE_STOP:
        return ProtectiveStop(
            f"{where}: protective stop; remove its cause, then unlock it on the pendant "
            "(or dashboard `unlock protective stop`, at least 5 s after the stop)"
        )
    if safety in (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP):
        return EmergencyStop(
            f"{where}: emergency stop ({safety.name}); release the button, then reset the "
            "robot on the pendant (power on, brake release)"
        )
    return DeviceFault(f"{where}: safety mode {safety.name}; the robot may not move until cleared")
