"""The Interface contract: what a person operates (sip/puff, 6-DoF mouse, tracked controller)."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

from assistio.lifecycle import Lifecycle
from assistio.messages import InterfaceSample
from assistio.plugin import Plugin, PluginConfig
from assistio.sim import SimContext


@dataclass(frozen=True, slots=True)
class InterfaceInfo:
    """What an interface produces, known before it connects."""

    channels: tuple[str, ...]
    units: tuple[str, ...]
    rate_hz: float
    buttons: tuple[str, ...] = ()
    has_pose: bool = False


class Interface(Lifecycle, Plugin):
    """An input device; `read()` returns its latest sample without blocking."""

    def __init__(
        self, config: PluginConfig, *, name: str = "interface", sim: SimContext | None = None
    ) -> None:
        super().__init__()
        self.config = config
        self.name = name
        self.sim = sim

    @property
    @abstractmethod
    def info(self) -> InterfaceInfo:
        """Channels, units and nominal rate; readable without connecting."""

    def read(self) -> InterfaceSample:
        """The latest sample; allowed once configured (configure reads, it never moves),
        and in ERROR (what the device last reported)."""
        self.require_readable()
        return self._reporting(self._read)

    @abstractmethod
    def _read(self) -> InterfaceSample: ...
