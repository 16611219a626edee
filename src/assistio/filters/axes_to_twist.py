"""Raw interface axes to a Cartesian twist: the plainest teleoperation map."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field, field_validator

from assistio.filter import Filter
from assistio.frame import Frame
from assistio.messages import Twist
from assistio.plugin import PluginConfig


class AxesToTwistConfig(PluginConfig):
    #: For each twist component [vx vy vz wx wy wz], the interface channel index, or -1.
    axes: tuple[int, int, int, int, int, int] = (0, 1, 2, 3, 4, 5)
    #: Full-scale channel value to m/s (linear) and rad/s (angular).
    linear_scale: Annotated[float, Field(gt=0)] = 0.1
    angular_scale: Annotated[float, Field(gt=0)] = 0.5
    #: Channel magnitudes below this are treated as zero (sensor noise).
    deadband: Annotated[float, Field(ge=0, lt=1)] = 0.0

    @field_validator("axes")
    @classmethod
    def _indices(cls, axes: tuple[int, ...]) -> tuple[int, ...]:
        if any(a < -1 for a in axes):
            raise ValueError("channel indices are >= 0, or -1 for an unused component")
        return axes


class AxesToTwist(Filter):
    """twist_i = scale * channel[axes_i], with a deadband; channels are normalised (-1..1)."""

    Config = AxesToTwistConfig
    reads = ("sample",)
    writes = ("twist",)

    def __init__(self, config: AxesToTwistConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self._index = np.array([max(a, 0) for a in config.axes])
        scale = np.array([config.linear_scale] * 3 + [config.angular_scale] * 3)
        self._scale = np.where(np.array(config.axes) >= 0, scale, 0.0)
        self._deadband = config.deadband

    def step(self, frame: Frame) -> None:
        sample = frame.sample
        if sample is None:
            return
        channels = sample.channels
        if channels.size <= self._index.max():
            raise ValueError(
                f"{self.name}: needs channel {self._index.max()}, interface has {channels.size}"
            )
        raw = channels[self._index]
        if self._deadband:
            raw = np.where(np.abs(raw) < self._deadband, 0.0, raw)
        frame.twist = Twist(frame.t, raw * self._scale)
