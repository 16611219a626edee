"""`modal-control`: five sip/puff actions drive seven control modes of an arm.

Modes x, y, z, roll, pitch, yaw, gripper sit in a fixed cycle. A hard puff (sip)
switches to the next (previous) mode, with wrap, once per hard action however long it
is held; a soft puff (sip) moves in the positive (negative) direction of the current
mode. In the latch paradigm a soft action starts motion that continues until the next
soft action or a mode switch, so the user need not sustain the pressure.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from assistio.filter import Filter, StageContext
from assistio.frame import Frame
from assistio.messages import GripperCommand, SipPuff, Twist
from assistio.plugin import PluginConfig

MODES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
#: What a soft sip / soft puff does in each mode, as the mode display says it.
MODE_MOTIONS = {
    "x": ("-x (back)", "+x (forward)"),
    "y": ("-y (right)", "+y (left)"),
    "z": ("-z (down)", "+z (up)"),
    "roll": ("roll -", "roll +"),
    "pitch": ("pitch -", "pitch +"),
    "yaw": ("yaw -", "yaw +"),
    "gripper": ("close", "open"),
}
#: The key under which the current mode is posted for simulated users to see.
DISPLAY_KEY = "mode-display"

Speed = Annotated[float, Field(gt=0)]


class ModalControlConfig(PluginConfig):
    linear_speed: Speed = 0.05  # m/s
    angular_speed: Speed = 0.3  # rad/s
    gripper_speed: Speed = 0.5  # fraction of full opening per second
    start_mode: Literal["x", "y", "z", "roll", "pitch", "yaw", "gripper"] = "x"
    paradigm: Literal["momentary", "latch"] = "momentary"
    #: Draw the mode display above the status line of `assistio run`.
    display: bool = True


class ModalControl(Filter):
    """Interface-level actions to a twist (six modes) or a gripper command (one)."""

    Config = ModalControlConfig
    reads = ("action",)
    writes = ("twist", "gripper")

    def __init__(self, config: ModalControlConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self._start = MODES.index(config.start_mode)
        self._speeds = [config.linear_speed] * 3 + [config.angular_speed] * 3
        self._board: dict[str, object] | None = None
        self.reset()

    def setup(self, context: StageContext) -> None:
        self._board = context.services.display

    def reset(self) -> None:
        self.mode_index = self._start
        self.switches = 0
        self._previous = SipPuff.NULL
        self._latched = 0  # latch paradigm: -1, 0 or +1

    @property
    def mode(self) -> str:
        return MODES[self.mode_index]

    def step(self, frame: Frame) -> None:
        action = frame.action
        label = SipPuff(action.label) if action is not None else SipPuff.NULL
        onset = label != self._previous
        self._previous = label
        switched = False
        if onset and label in (SipPuff.HARD_PUFF, SipPuff.HARD_SIP):
            step = 1 if label is SipPuff.HARD_PUFF else -1
            self.mode_index = (self.mode_index + step) % len(MODES)
            self.switches += 1
            self._latched = 0
            switched = True
        direction = self._direction(label, onset)
        self._command(frame, direction)
        frame.annotate(self.name, mode=self.mode, switched=switched, direction=direction)
        if self._board is not None:
            self._board[DISPLAY_KEY] = (self.mode, self.switches)

    def _direction(self, label: SipPuff, onset: bool) -> int:
        soft = {SipPuff.SOFT_PUFF: 1, SipPuff.SOFT_SIP: -1}.get(label, 0)
        if self.config.paradigm == "momentary":  # type: ignore[attr-defined]
            return soft
        if onset and soft:
            self._latched = 0 if self._latched else soft
        return self._latched

    def _command(self, frame: Frame, direction: int) -> None:
        if self.mode == "gripper":
            speed = self.config.gripper_speed  # type: ignore[attr-defined]
            frame.gripper = GripperCommand(frame.t, direction * speed)
            frame.twist = Twist(frame.t, np.zeros(6))
            return
        values = np.zeros(6)
        values[self.mode_index] = direction * self._speeds[self.mode_index]
        frame.twist = Twist(frame.t, values)
        frame.gripper = GripperCommand(frame.t, 0.0)

    def status_lines(self, frame: Frame) -> list[str]:
        """The mode display (paper Fig. 5) as text: the cycle, the current mode marked."""
        if not self.config.display:  # type: ignore[attr-defined]
            return []
        return render_mode_display(self.mode)


def render_mode_display(current: str) -> list[str]:
    """One line per mode in cycle order; the current one marked, with its soft motions."""
    lines = ["modes (hard puff: next, hard sip: previous)"]
    for name in MODES:
        sip, puff = MODE_MOTIONS[name]
        mark = "\x1b[1;32m(*)\x1b[0m" if name == current else "( )"
        lines.append(f"  {mark} {name:<8} soft sip: {sip:<12} soft puff: {puff}")
    return lines
