"""What a filter may know about the pipeline it runs in: read-only views, never devices.

A filter that held the live `Arm` could command it around the safety stage, and one that
held the simulators could reach into the world; so filters get a view of each device
(description, kinematics, the last measured state) and the few services a stage
legitimately needs (the pipeline's folder, the display a person sees).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from assistio.arm import Arm, ArmCapabilities
    from assistio.devices import DeviceDescription
    from assistio.interface import Interface, InterfaceInfo
    from assistio.kinematics import KinematicModel
    from assistio.messages import ArmState


class ArmView:
    """The arm as a filter sees it: what it is and what it last measured.

    It holds copies of the arm's description, never the driver, so no path leads from a
    filter to `Arm.write`.
    """

    __slots__ = ("_state", "capabilities", "description", "kinematics", "name")

    def __init__(self, arm: Arm) -> None:
        self.name: str = arm.name
        self.capabilities: ArmCapabilities = arm.capabilities
        self.description: DeviceDescription = arm.description
        self.kinematics: KinematicModel = arm.kinematics
        self._state: ArmState | None = None

    @property
    def state(self) -> ArmState | None:
        """The last state the runner read (the same as the frame's), None before the run."""
        return self._state

    def _update(self, state: ArmState | None) -> None:
        self._state = state


@dataclass(frozen=True, slots=True)
class InterfaceView:
    """The interface as a filter sees it: its name, channels, units and rate."""

    name: str
    info: InterfaceInfo

    @classmethod
    def of(cls, interface: Interface) -> InterfaceView:
        return cls(interface.name, interface.info)


@dataclass(frozen=True, slots=True)
class PipelineServices:
    """The pipeline's folder, for relative paths, and the display board the person sees.

    `display` is what a mode display shows (filters post, a status line or a simulated
    operator reads); it is the only state a filter shares outside the frame.
    """

    base_dir: Path = field(default_factory=Path.cwd)
    display: dict[str, Any] = field(default_factory=dict)

    def resolve(self, path: str | Path) -> Path:
        """A path from the pipeline file, relative to the file's folder."""
        p = Path(path)
        return p if p.is_absolute() else self.base_dir / p


@dataclass(frozen=True, slots=True)
class StageContext:
    """Given to every filter once, before the run, after the devices are configured."""

    rate_hz: float
    arm: ArmView | None = None
    interface: InterfaceView | None = None
    services: PipelineServices = field(default_factory=PipelineServices)
