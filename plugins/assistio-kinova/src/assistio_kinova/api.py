"""The SDK calls the driver makes, each checked and all serialised by one lock.

The SDK keeps global state and is not documented as thread-safe, while the driver
calls it from the pipeline thread (state reads) and its streaming thread (points):
one lock makes every call atomic. ctypes releases the GIL during each call.
"""

from __future__ import annotations

import ctypes
import threading
from typing import Any

from assistio_kinova.errors import check
from assistio_kinova.sdk import (
    AngularPosition,
    CartesianPosition,
    DeviceList,
    KinovaDevice,
    TrajectoryPoint,
)

__all__ = ["KinovaAPI"]


class KinovaAPI:
    """A loaded SDK library (or any object with its functions) with checked calls; their
    errors name `device` (the arm's stage name)."""

    def __init__(self, library: Any, device: str = "") -> None:
        self.library = library
        self.device = device
        self.lock = threading.Lock()

    def call(self, name: str, *args: Any) -> None:
        """Call one SDK function; a code other than NO_ERROR_KINOVA raises its error."""
        with self.lock:
            code = getattr(self.library, name)(*args)
        check(name, int(code), self.device)

    def devices(self) -> list[KinovaDevice]:
        """The arms the SDK sees (GetDevices)."""
        found, result = DeviceList(), ctypes.c_int(0)
        with self.lock:
            count = int(self.library.GetDevices(found, ctypes.byref(result)))
        check("GetDevices", result.value, self.device)
        return [found[i] for i in range(max(0, min(count, len(found))))]

    def angular(self, name: str) -> AngularPosition:
        """GetAngularPosition / Velocity / Force / Current into a fresh structure."""
        out = AngularPosition()
        self.call(name, ctypes.byref(out))
        return out

    def cartesian(self) -> CartesianPosition:
        out = CartesianPosition()
        self.call("GetCartesianPosition", ctypes.byref(out))
        return out

    def send(self, point: TrajectoryPoint) -> None:
        """Append one point to the controller's FIFO (SendBasicTrajectory, by value)."""
        self.call("SendBasicTrajectory", point)
