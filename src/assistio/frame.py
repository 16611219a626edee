"""The frame: everything one pipeline tick knows, built up stage by stage."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from assistio.messages import (
    ArmCommand,
    ArmState,
    GripperCommand,
    ImpedanceCommand,
    InterfaceAction,
    InterfaceSample,
    JointCommand,
    Twist,
)

#: Signals a frame carries as attributes; filters may also exchange others through `data`.
STANDARD_SIGNALS = ("sample", "state", "action", "twist", "joint", "impedance", "gripper")
#: The signals that make up a command to the arm.
COMMAND_SIGNALS = ("twist", "joint", "impedance", "gripper")


@dataclass(slots=True)
class Frame:
    """One tick: time, the interface sample, the arm state and the command being built.

    Filters read and write the signals they declare; `annotations[filter]` holds what a
    filter wants recorded (entropy, mode, goal weights, ...).
    """

    t: float
    tick: int
    sample: InterfaceSample | None = None
    state: ArmState | None = None
    action: InterfaceAction | None = None
    twist: Twist | None = None
    joint: JointCommand | None = None
    impedance: ImpedanceCommand | None = None
    gripper: GripperCommand | None = None
    data: dict[str, Any] = field(default_factory=dict)
    annotations: dict[str, dict[str, Any]] = field(default_factory=dict)

    def get(self, signal: str) -> Any:
        if signal in STANDARD_SIGNALS:
            return getattr(self, signal)
        return self.data.get(signal)

    def set(self, signal: str, value: Any) -> None:
        if signal in STANDARD_SIGNALS:
            setattr(self, signal, value)
        else:
            self.data[signal] = value

    def annotate(self, stage: str, **values: Any) -> None:
        self.annotations.setdefault(stage, {}).update(values)

    def command(self) -> ArmCommand:
        """The command the filters built, as one value for the safety stage."""
        return ArmCommand(
            twist=self.twist, joint=self.joint, impedance=self.impedance, gripper=self.gripper
        )
