"""`breeze`: the Sip/Puff Breeze as an Interface, read by its own I/O thread.

HID reports arrive when the device sends them, so a thread reads them as they come
and keeps the latest; `read()` never blocks and holds the last value. A device that
never reports leaves the configure-time zero sample in place, which goes stale, so
the safety stage stops the arm instead of acting on an invented value.
"""

from __future__ import annotations

import threading
from typing import Annotated, Literal, Self

import numpy as np
from pydantic import Field, model_validator

from assistio import clock, devices, hid
from assistio.errors import DeviceFault
from assistio.interface import Interface, InterfaceInfo
from assistio.messages import InterfaceSample
from assistio.plugin import PluginConfig
from assistio.sim import SimContext
from assistio_breeze.report import CorruptReport, ReportLayout, TruncatedReport, decode

UsbId = Annotated[int, Field(ge=1, le=0xFFFF)]
#: Bytes asked of each read: more than a report, so an over-long one is seen as such.
READ_SIZE = 64


class BreezeConfig(PluginConfig):
    #: `hidraw`: the real device through hidapi; `inprocess`: the emulator's virtual bus.
    transport: Literal["hidraw", "inprocess"] = "hidraw"
    #: Open exactly this device (e.g. /dev/hidraw3) instead of searching.
    path: str | None = None
    #: USB ids, when known: they replace the string match (set both).
    vendor_id: UsbId | None = None
    product_id: UsbId | None = None
    #: Overrides of the strings matched when no ids are set.
    manufacturer: str | None = None
    product: str | None = None
    #: Device description with the report layout and rates.
    device: str = "breeze"
    #: Read timeout of the I/O thread: bounds how late an unplug or close is noticed.
    read_timeout_ms: Annotated[int, Field(ge=1, le=100)] = 20

    @model_validator(mode="after")
    def _both_ids(self) -> Self:
        if (self.vendor_id is None) != (self.product_id is None):
            raise ValueError("set both vendor_id and product_id, or neither")
        return self

    def match(self) -> hid.HidMatch:
        """The device match: configured ids, else the description's strings (overridable)."""
        if self.vendor_id is not None and self.product_id is not None:
            return hid.HidMatch((self.vendor_id,), (self.product_id,))
        protocol = devices.load(self.device).protocol
        return hid.HidMatch(
            manufacturer=self.manufacturer or str(protocol.get("manufacturer", "")),
            product=self.product or str(protocol.get("product", "")),
        )


class Breeze(Interface):
    """Channels: pressure in Pa and normalised to [-1, 1], both sip positive, puff negative."""

    Config = BreezeConfig

    def runs_on_simulated_clock(self) -> bool:
        return self.settings.transport == "inprocess"  # hidraw is real time

    def __init__(
        self, config: BreezeConfig, *, name: str = "interface", sim: SimContext | None = None
    ) -> None:
        super().__init__(config, name=name, sim=sim)
        self.settings = config
        description = devices.load(config.device)
        self.layout = ReportLayout.from_protocol(description.protocol)
        self._rate_hz = float(description.rates.get("report_hz", 120.0))
        self._lock = threading.Lock()
        self._latest = self._zero(clock.now())
        self._handle: hid.HidHandle | None = None
        self._thread: clock.Thread | None = None
        self._stop = clock.Event()
        self._error: BaseException | None = None
        self.path: str | None = None
        self.reports = 0
        self.truncated = 0
        self.corrupt = 0

    @property
    def info(self) -> InterfaceInfo:
        return InterfaceInfo(
            channels=("pressure_pa", "pressure"),
            units=("Pa", "1"),
            rate_hz=self._rate_hz,
            buttons=("puff_switch", "sip_switch"),
        )

    # Lifecycle -----------------------------------------------------------------------------
    def _on_configure(self) -> None:
        cfg = self.settings
        backend = hid.get_backend(cfg.transport)
        path = cfg.path or hid.find_device(backend, cfg.match(), "Breeze").path
        self._handle = backend.open(path)
        self.path = path
        self._latest = self._zero(clock.now())
        self._error = None  # the I/O error of an earlier connection: recover() configures again
        self._stop.clear()
        self._thread = clock.Thread(
            target=self._run, name=f"assistio-{self.name}-breeze", daemon=True
        )
        self._thread.start()

    def _on_close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join()
        handle, self._handle = self._handle, None
        if handle is not None:
            handle.close()

    def _read(self) -> InterfaceSample:
        with self._lock:
            return self._latest

    def _check(self) -> None:
        if self._error is not None:
            raise self._error

    # I/O thread ----------------------------------------------------------------------------
    def _zero(self, t: float) -> InterfaceSample:
        return InterfaceSample(t, 0, np.zeros(2), (False, False))

    def _run(self) -> None:
        handle, timeout = self._handle, self.settings.read_timeout_ms
        assert handle is not None
        try:
            while not self._stop.is_set():
                try:
                    data = handle.read(READ_SIZE, timeout)
                except OSError as exc:
                    if not self._stop.is_set():
                        self._error = DeviceFault(f"{self.name}: Breeze at {self.path}: {exc}")
                    return
                if data:
                    self._accept(data, clock.now())
        except Exception as exc:  # surfaced by check(), never swallowed
            self._error = exc

    def _accept(self, data: bytes, t: float) -> None:
        try:
            report = decode(data, self.layout)
        except TruncatedReport:
            self.truncated += 1
            return
        except CorruptReport:
            self.corrupt += 1
            return
        self.reports += 1
        pa = report.pressure_pa
        sample = InterfaceSample(
            t,
            self.reports,
            np.array([pa, pa / self.layout.full_scale_pa]),
            (report.puff_switch, report.sip_switch),
        )
        with self._lock:
            self._latest = sample
