"""The Origin Instruments Sip/Puff Breeze as an assistio interface (Joystick Plus mode)."""

from assistio_breeze.driver import Breeze, BreezeConfig
from assistio_breeze.report import (
    BreezeReport,
    CorruptReport,
    ReportLayout,
    TruncatedReport,
    decode,
)

__all__ = [
    "Breeze",
    "BreezeConfig",
    "BreezeReport",
    "CorruptReport",
    "ReportLayout",
    "TruncatedReport",
    "decode",
]
