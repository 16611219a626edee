"""Universal Robots' numbering of robot, safety, runtime and joint modes.

RTDE carries the numbers and the dashboard server the names, so one enum per concept
serves both.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "JointMode",
    "RobotMode",
    "RuntimeState",
    "SafetyMode",
    "robot_status_bits",
    "safety_status_bits",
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


class RuntimeState(IntEnum):
    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


class JointMode(IntEnum):
    POWER_OFF = 239
    RUNNING = 253
    IDLE = 255


def robot_status_bits(mode: RobotMode, program_running: bool) -> int:
    """Bit 0 power on, bit 1 program running (teach and power buttons never pressed)."""
    powered = mode in (RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING)
    return int(powered) | int(program_running) << 1


_SAFETY_BIT = {
    SafetyMode.NORMAL: 0,
    SafetyMode.REDUCED: 1,
    SafetyMode.PROTECTIVE_STOP: 2,
    SafetyMode.RECOVERY: 3,
    SafetyMode.SAFEGUARD_STOP: 4,
    SafetyMode.SYSTEM_EMERGENCY_STOP: 5,
    SafetyMode.ROBOT_EMERGENCY_STOP: 6,
    SafetyMode.VIOLATION: 8,
    SafetyMode.FAULT: 9,
}


def safety_status_bits(mode: SafetyMode) -> int:
    """The mode's own bit; emergency stops also set bit 7 and every stop bit 10."""
    bits = 1 << _SAFETY_BIT[mode]
    if mode in (SafetyMode.SYSTEM_EMERGENCY_STOP, SafetyMode.ROBOT_EMERGENCY_STOP):
        bits |= 1 << 7
    if mode not in (SafetyMode.NORMAL, SafetyMode.REDUCED):
        bits |= 1 << 10
    return bits
