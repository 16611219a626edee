"""The frame: everything one pipeline tick knows, built up stage by stage."""

from __future__ import annotations

import operator
from collections.abc import Mapping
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
    Sensors,
    TrackedPose,
    Twist,
    World,
    Wrench,
)

#: Signals a frame carries as attributes; filters may also exchange others through `data`.
STANDARD_SIGNALS = (
    "sample", "state", "pose", "wrench", "sensors", "world",
    "action", "twist", "joint", "impedance", "gripper",
)  # fmt: skip
#: What the devices measured: the safety stage checks them, so no filter may replace them.
INPUT_SIGNALS = ("sample", "state")
#: The signals that make up a command to the arm.
COMMAND_SIGNALS = ("twist", "joint", "impedance", "gripper")


def signal_json(value: Any) -> Any:
    """A signal's value as the recorder writes it (sensor arrays by name, messages as JSON)."""
    if hasattr(value, "to_json"):
        return value.to_json()
    if isinstance(value, Mapping):
        return {str(k): signal_json(v) for k, v in value.items()}
    return value


def changed(before: tuple[Any, ...], after: tuple[Any, ...]) -> list[str]:
    """The signals whose value in `after` is not the same object as in `before` (two
    `Frame.snapshot`s)."""
    if len(after) == len(before) and all(map(operator.is_, after, before)):
        return []  # the common case, checked in C
    n = len(STANDARD_SIGNALS)
    names = [s for s, a, b in zip(STANDARD_SIGNALS, after, before, strict=False) if a is not b]
    old, new = dict(before[n:]), dict(after[n:])
    return names + [k for k in old.keys() | new.keys() if old.get(k) is not new.get(k)]


@dataclass(slots=True)
class Frame:
    """One tick: time, the interface sample, the arm state and the command being built.

    The runner fills `pose` from the sample and `wrench` and `sensors` from the arm state
    when the devices measure them; filters read and write the signals they declare;
    `annotations[filter]` holds what a filter wants recorded (entropy, mode, goal weights).
    """

    t: float
    tick: int
    sample: InterfaceSample | None = None
    state: ArmState | None = None
    pose: TrackedPose | None = None
    wrench: Wrench | None = None
    sensors: Sensors | None = None
    world: World | None = None
    action: InterfaceAction | None = None
    twist: Twist | None = None
    joint: JointCommand | None = None
    impedance: ImpedanceCommand | None = None
    gripper: GripperCommand | None = None
    data: dict[str, Any] = field(default_factory=dict)
    annotations: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def of(cls, t: float, tick: int, sample: InterfaceSample | None,
           state: ArmState | None) -> Frame:  # fmt: skip
        """A tick's frame with what the devices measured filled in."""
        return cls(
            t, tick, sample, state,
            pose=sample.pose if sample is not None else None,
            wrench=state.wrench if state is not None else None,
            sensors=(state.sensors or None) if state is not None else None,
        )  # fmt: skip

    def get(self, signal: str) -> Any:
        if signal in STANDARD_SIGNALS:
            return getattr(self, signal)
        return self.data.get(signal)

    def set(self, signal: str, value: Any) -> None:
        if signal in STANDARD_SIGNALS:
            setattr(self, signal, value)
        else:
            self.data[signal] = value

    def snapshot(self) -> tuple[Any, ...]:
        """Every signal's current value, to find what a stage changed (see `changed`)."""
        values = tuple(getattr(self, s) for s in STANDARD_SIGNALS)
        return values + tuple(self.data.items()) if self.data else values

    def annotate(self, stage: str, **values: Any) -> None:
        self.annotations.setdefault(stage, {}).update(values)

    def command(self) -> ArmCommand:
        """The command the filters built, as one value for the safety stage."""
        return ArmCommand(
            twist=self.twist, joint=self.joint, impedance=self.impedance, gripper=self.gripper
        )
