"""`threshold-map`: the clinical standard sip/puff map, pressure to five actions.

The normalised pressure p (sip positive, puff negative) is cut by magnitude:
|p| < zero is null, then soft up to soft_max, a dead band (null) up to hard_min,
then hard. Thresholds come from the device description; each user may override them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import Field, model_validator

from assistio import devices
from assistio.errors import ConfigurationError
from assistio.filter import Filter, StageContext
from assistio.frame import Frame
from assistio.messages import InterfaceAction, SipPuff
from assistio.plugin import PluginConfig

Fraction = Annotated[float, Field(gt=0, le=1)]


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Magnitudes of normalised pressure that separate null, soft, dead band and hard."""

    zero: float
    soft_max: float
    hard_min: float

    def __post_init__(self) -> None:
        if not 0 <= self.zero < self.soft_max <= self.hard_min <= 1:
            raise ValueError(
                f"thresholds must satisfy 0 <= zero < soft_max <= hard_min <= 1, got {self}"
            )

    @classmethod
    def from_device(cls, name: str, **overrides: float | None) -> Thresholds:
        table: dict[str, Any] = dict(devices.load(name).thresholds)
        table.update({k: v for k, v in overrides.items() if v is not None})
        try:
            return cls(float(table["zero"]), float(table["soft_max"]), float(table["hard_min"]))
        except KeyError as exc:
            raise ConfigurationError(
                f"device {name}: [thresholds] {exc.args[0]} is missing"
            ) from None


def classify(pressure: float, thresholds: Thresholds) -> SipPuff:
    """The standard map of one normalised pressure value."""
    magnitude = abs(pressure)
    if magnitude < thresholds.zero:
        return SipPuff.NULL
    sip = pressure > 0
    if magnitude <= thresholds.soft_max:
        return SipPuff.SOFT_SIP if sip else SipPuff.SOFT_PUFF
    if magnitude < thresholds.hard_min:
        return SipPuff.NULL  # dead band between soft and hard
    return SipPuff.HARD_SIP if sip else SipPuff.HARD_PUFF


class ThresholdMapConfig(PluginConfig):
    #: Device description with the default [thresholds].
    device: str = "breeze"
    #: The interface channel holding the normalised pressure: its name or its index.
    channel: str | int = "pressure"
    #: Per-user overrides of the device's thresholds.
    zero: Annotated[float, Field(ge=0, lt=1)] | None = None
    soft_max: Fraction | None = None
    hard_min: Fraction | None = None
    #: Output rate of actions (Hz); default: the device's `action_hz` (60 for the Breeze).
    rate_hz: Annotated[float, Field(gt=0)] | None = None

    @model_validator(mode="after")
    def _valid_thresholds(self) -> ThresholdMapConfig:
        self.thresholds()
        return self

    def thresholds(self) -> Thresholds:
        try:
            return Thresholds.from_device(
                self.device, zero=self.zero, soft_max=self.soft_max, hard_min=self.hard_min
            )
        except ValueError as exc:  # pydantic turns it into a key-naming error
            raise ValueError(str(exc)) from None


class ThresholdMap(Filter):
    """Samples the pressure at the action rate and emits the standard-map action."""

    Config = ThresholdMapConfig
    reads = ("sample",)
    writes = ("action",)

    def __init__(self, config: ThresholdMapConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self.thresholds = config.thresholds()
        rate = config.rate_hz or float(devices.load(config.device).rates.get("action_hz", 60.0))
        self.period = 1.0 / rate
        self._index = config.channel if isinstance(config.channel, int) else -1
        self._action: InterfaceAction | None = None
        self._next = 0.0

    def setup(self, context: StageContext) -> None:
        channel = self.config.channel  # type: ignore[attr-defined]
        channels = context.interface.info.channels  # type: ignore[attr-defined]
        if isinstance(channel, str):
            if channel not in channels:
                raise ConfigurationError(
                    f"{self.name}: the interface has no channel {channel!r} "
                    f"(it has: {', '.join(channels)})"
                )
            self._index = channels.index(channel)
        elif not 0 <= channel < len(channels):
            raise ConfigurationError(f"{self.name}: channel {channel} out of range")

    def reset(self) -> None:
        self._action = None
        self._next = 0.0

    def step(self, frame: Frame) -> None:
        sample = frame.sample
        if sample is None:
            return
        if self._action is None or frame.t >= self._next:
            label = classify(float(sample.channels[self._index]), self.thresholds)
            self._action = InterfaceAction(frame.t, label)
            # Keep the 60 Hz grid even if a tick comes late.
            self._next = max(self._next + self.period, frame.t + self.period / 2)
        else:
            # Between action updates the action holds, restamped so it is not stale.
            self._action = InterfaceAction(frame.t, self._action.label)
        frame.action = self._action
        frame.annotate(self.name, action=str(self._action.label))
