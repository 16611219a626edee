"""The Filter contract: a stateful stage between interface and arm."""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

from assistio.context import ArmView, InterfaceView, PipelineServices, StageContext
from assistio.frame import Frame
from assistio.plugin import Plugin, PluginConfig

__all__ = ["ArmView", "Filter", "InterfaceView", "PipelineServices", "StageContext"]


class Filter(Plugin):
    """Reads some frame signals, writes others; the pipeline checks the chain at load time."""

    #: Signals the filter needs upstream (see assistio.frame.STANDARD_SIGNALS).
    reads: ClassVar[tuple[str, ...]] = ()
    #: Signals the filter sets; changing any other is an error. A signal an earlier stage
    #: already writes may only be written by a filter that reads it too (it modifies it),
    #: so two stages never race for one command, as claimed command interfaces in
    #: ros2_control.
    writes: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: PluginConfig, *, name: str) -> None:
        self.config = config
        self.name = name

    @classmethod
    def ports(cls, config: PluginConfig) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(reads, writes) for this configuration; override when they depend on it."""
        return cls.reads, cls.writes

    def runs_on_simulated_clock(self) -> bool:
        return True  # a filter computes within the runner's tick; it has no time of its own

    def setup(self, context: StageContext) -> None:
        """Learn about the arm and interface once devices are configured."""

    def reset(self) -> None:
        """Forget all state, as at the start of a run."""

    @abstractmethod
    def step(self, frame: Frame) -> None:
        """Read the declared signals of `frame` and write the declared outputs."""
