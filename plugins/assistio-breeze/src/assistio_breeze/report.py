"""The Breeze input report in Joystick Plus mode: two switch bits and the pressure on X/Y.

The layout lives in ``devices/breeze/device.toml`` [protocol] because it is an
assumption until read from hardware; this module only interprets those numbers.

Sign convention: ``pressure_pa`` is positive for a sip and negative for a puff (the
negated gauge pressure), ``sip_sign * count / full_scale_count * full_scale_pa``, so
the normalised channel ``pressure_pa / full_scale_pa`` is what the threshold map reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from assistio.errors import ConfigurationError, ProtocolError

PUFF_BIT = 0x01
SIP_BIT = 0x02
SWITCH_BITS = PUFF_BIT | SIP_BIT


class TruncatedReport(ProtocolError):
    """A report of the wrong length: the device or the transport cut it."""


class CorruptReport(ProtocolError):
    """A report of the right length that cannot be a Joystick Plus report."""


@dataclass(frozen=True, slots=True)
class ReportLayout:
    """Where the fields sit and how counts scale to pascal."""

    report_id: int
    length: int
    buttons_offset: int
    x_offset: int
    y_offset: int
    axis: Literal["x", "y"]
    full_scale_pa: float
    full_scale_count: int
    sip_sign: int

    @classmethod
    def from_protocol(cls, protocol: Mapping[str, Any]) -> ReportLayout:
        """The layout of a device description's [protocol] table."""
        try:
            layout = cls(
                report_id=int(protocol["report_id"]),
                length=int(protocol["report_length"]),
                buttons_offset=int(protocol["buttons_offset"]),
                x_offset=int(protocol["x_offset"]),
                y_offset=int(protocol["y_offset"]),
                axis=protocol["axis"],
                full_scale_pa=float(protocol["full_scale_pa"]),
                full_scale_count=int(protocol["full_scale_count"]),
                sip_sign=int(protocol["sip_sign"]),
            )
        except KeyError as exc:
            raise ConfigurationError(f"breeze [protocol]: {exc.args[0]} is missing") from None
        offsets = (layout.buttons_offset, layout.x_offset, layout.y_offset)
        if layout.axis not in ("x", "y") or layout.sip_sign not in (1, -1):
            raise ConfigurationError("breeze [protocol]: axis must be x or y, sip_sign 1 or -1")
        in_range = all(0 <= o < layout.length for o in offsets)
        if not in_range or not 0 < layout.full_scale_count < 128:
            raise ConfigurationError("breeze [protocol]: offsets or full_scale_count out of range")
        return layout

    @property
    def size(self) -> int:
        """Bytes on the wire, with the report id byte when the device sends one."""
        return self.length + (1 if self.report_id else 0)

    @property
    def pa_per_count(self) -> float:
        """The quantisation step of the pressure."""
        return self.full_scale_pa / self.full_scale_count


@dataclass(frozen=True, slots=True)
class BreezeReport:
    """One decoded report: the hardware switches and the pressure."""

    puff_switch: bool
    sip_switch: bool
    count: int
    pressure_pa: float


def _signed(byte: int) -> int:
    return byte - 256 if byte & 0x80 else byte


def decode(data: bytes, layout: ReportLayout) -> BreezeReport:
    """Decode one report; raise `TruncatedReport` or `CorruptReport` instead of guessing."""
    if len(data) != layout.size:
        raise TruncatedReport(f"Breeze report of {len(data)} bytes, expected {layout.size}")
    if layout.report_id:
        if data[0] != layout.report_id:
            raise CorruptReport(f"Breeze report id {data[0]}, expected {layout.report_id}")
        data = data[1:]
    buttons = data[layout.buttons_offset]
    if buttons & ~SWITCH_BITS:
        raise CorruptReport(f"Breeze report has padding bits set: {buttons:#04x}")
    x, y = _signed(data[layout.x_offset]), _signed(data[layout.y_offset])
    if x != y:
        raise CorruptReport(f"Breeze report axes differ: x={x} y={y}")
    count = x if layout.axis == "x" else y
    if abs(count) > layout.full_scale_count:
        raise CorruptReport(f"Breeze pressure count {count} is beyond full scale")
    return BreezeReport(
        puff_switch=bool(buttons & PUFF_BIT),
        sip_switch=bool(buttons & SIP_BIT),
        count=count,
        pressure_pa=layout.sip_sign * count * layout.full_scale_pa / layout.full_scale_count,
    )
