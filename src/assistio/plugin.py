"""What every plugin class shares: a typed, strict configuration model."""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict


class PluginConfig(BaseModel):
    """Base of each plugin's options table; unknown keys and wrong types are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Plugin:
    """A class a pipeline can name: it validates its own table with `Config`."""

    Config: ClassVar[type[PluginConfig]] = PluginConfig

    def runs_on_simulated_clock(self) -> bool:
        """Whether all its threads and waits go through `assistio.clock`, so that a
        `clock = "simulated"` run may drive it. Real devices and sockets cannot."""
        return False
