"""The Arm contract: a robot arm that takes commands and reports its state."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

from assistio import devices
from assistio.devices import DeviceDescription
from assistio.kinematics import KinematicModel
from assistio.lifecycle import Lifecycle
from assistio.messages import ArmCommand, ArmState
from assistio.plugin import Plugin, PluginConfig
from assistio.sim import SimContext


class CommandMode(StrEnum):
    JOINT_VELOCITY = "joint-velocity"
    JOINT_POSITION = "joint-position"
    TWIST = "twist"
    CARTESIAN_IMPEDANCE = "cartesian-impedance"
    JOINT_IMPEDANCE = "joint-impedance"
    GRIPPER = "gripper"


#: The frame signal that carries each command mode.
MODE_SIGNAL = {
    CommandMode.JOINT_VELOCITY: "joint",
    CommandMode.JOINT_POSITION: "joint",
    CommandMode.TWIST: "twist",
    CommandMode.CARTESIAN_IMPEDANCE: "impedance",
    CommandMode.JOINT_IMPEDANCE: "impedance",
    CommandMode.GRIPPER: "gripper",
}


@dataclass(frozen=True, slots=True)
class ArmCapabilities:
    """What an arm accepts, known before it connects."""

    device: str
    dof: int
    modes: frozenset[CommandMode]
    rate_hz: float
    #: The frame of the external wrench the arm estimates (`ArmState.wrench`), if any.
    wrench_frame: str | None = None
    #: The sensor arrays the arm reports (`ArmState.sensors`), by name.
    sensors: tuple[str, ...] = ()

    def accepts(self, signal: str) -> bool:
        """Whether a command signal can reach this arm (twist always can, through IK)."""
        if signal == "twist":
            return bool(self.modes & {CommandMode.TWIST, CommandMode.JOINT_VELOCITY})
        return any(MODE_SIGNAL[m] == signal for m in self.modes)


class Arm(Lifecycle, Plugin):
    """A robot arm; `write()` returns the command actually sent, after the driver's clipping."""

    #: Seconds a driver may keep executing its last command without a new one; the runner
    #: sets it to the pipeline's max_command_age before activation.
    command_timeout: float = 0.1

    def __init__(
        self, config: PluginConfig, *, name: str = "arm", sim: SimContext | None = None
    ) -> None:
        super().__init__()
        self.config = config
        self.name = name
        self.sim = sim

    @property
    @abstractmethod
    def capabilities(self) -> ArmCapabilities:
        """Degrees of freedom, command modes and rate; readable without connecting."""

    @cached_property
    def description(self) -> DeviceDescription:
        return devices.load(self.capabilities.device)

    @cached_property
    def kinematics(self) -> KinematicModel:
        return KinematicModel.from_device(self.description)

    def read(self) -> ArmState:
        """The measured state; once configured, and in ERROR too (what the arm reports)."""
        self.require_readable()
        return self._reporting(self._read)

    def write(self, command: ArmCommand) -> ArmCommand:
        """Send one command; `command.stop` asks for the arm's own safe stop."""
        self.require_active("write")
        if command.stop:
            return self._reporting(lambda: self._stop(command))
        return self._reporting(lambda: self._write(command))

    def _on_activate(self) -> None:
        self._seed(self._read())

    def _on_deactivate(self) -> None:
        self._stop(ArmCommand.stop_now(0.0, self.capabilities.dof, "deactivate"))

    def _seed(self, state: ArmState) -> None:
        """Make the measured state the held command, so activation never jumps."""

    @abstractmethod
    def _read(self) -> ArmState: ...

    @abstractmethod
    def _write(self, command: ArmCommand) -> ArmCommand: ...

    @abstractmethod
    def _stop(self, command: ArmCommand) -> ArmCommand:
        """Stop now, in the way that is safe for this arm; return what was sent."""
