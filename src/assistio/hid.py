"""USB HID access for interface drivers and their emulators: real hidraw or in-process.

Drivers talk to a `HidBackend`; the `hidraw` backend wraps the `hidapi` package, the
`inprocess` backend is a process-wide virtual bus that emulators plug devices into.
Both live in the core so a driver and its emulator meet here without importing each
other, and the same driver code runs against hardware and in the emulated tests.
"""

from __future__ import annotations

import errno
import importlib
import os
import sys
import threading
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Literal, Protocol

from assistio import clock, devices
from assistio.errors import DeviceNotFoundError

__all__ = [
    "HidBackend",
    "HidDeviceInfo",
    "HidHandle",
    "HidMatch",
    "HidapiBackend",
    "InProcessBackend",
    "ProbeResult",
    "VirtualHidDevice",
    "find_device",
    "get_backend",
    "permission_hint",
    "probe",
    "udev_rule",
    "virtual_bus",
]

BackendName = Literal["hidraw", "inprocess"]
UDEV_RULES_DIR = "/etc/udev/rules.d"
#: Reports a virtual handle queues for a slow reader; beyond this the oldest are dropped.
QUEUE_LENGTH = 64


@dataclass(frozen=True, slots=True)
class HidDeviceInfo:
    """One connected HID interface, as enumeration reports it."""

    path: str
    vendor_id: int
    product_id: int
    manufacturer: str = ""
    product: str = ""
    serial: str = ""
    interface_number: int = -1

    def describe(self) -> str:
        names = " ".join(s for s in (self.manufacturer, self.product) if s) or "unnamed"
        return f"{self.path} {self.vendor_id:04x}:{self.product_id:04x} {names}"


class HidHandle(Protocol):
    """An open device: blocking reads with a timeout, as hidapi's `device` has."""

    def read(self, size: int, timeout_ms: int) -> bytes:
        """One input report (at most `size` bytes); b"" on timeout; OSError once gone."""
        ...

    def write(self, data: bytes) -> int:
        """Send one output report; returns the bytes written."""
        ...

    def close(self) -> None:
        """Release the device; idempotent."""
        ...


class HidBackend(Protocol):
    """Lists and opens HID devices."""

    def enumerate(self) -> list[HidDeviceInfo]: ...

    def open(self, path: str) -> HidHandle: ...


# Matching and probing ---------------------------------------------------------------------


def _ids(value: Any) -> tuple[int, ...]:
    """An id or a list of ids from a device description; 0 means unknown."""
    values = value if isinstance(value, list | tuple) else [value]
    return tuple(int(v) for v in values if v)


@dataclass(frozen=True, slots=True)
class HidMatch:
    """Which devices a driver accepts: by ids when any are known, else by strings.

    Strings match case-insensitively as substrings, so a product string that turns
    out to be "Sip/Puff Breeze" on real hardware still matches "Breeze".
    """

    vendor_ids: tuple[int, ...] = ()
    product_ids: tuple[int, ...] = ()
    manufacturer: str = ""
    product: str = ""

    @classmethod
    def from_protocol(cls, protocol: Mapping[str, Any]) -> HidMatch:
        """The match of a device description's [protocol] table."""
        return cls(
            _ids(protocol.get("vendor_id", 0)),
            _ids(protocol.get("product_id", 0)),
            str(protocol.get("manufacturer", "")),
            str(protocol.get("product", "")),
        )

    @property
    def by_ids(self) -> bool:
        return bool(self.vendor_ids or self.product_ids)

    @property
    def empty(self) -> bool:
        return not (self.by_ids or self.manufacturer or self.product)

    def matches(self, info: HidDeviceInfo) -> bool:
        if self.empty:
            return False
        if self.by_ids:
            return (not self.vendor_ids or info.vendor_id in self.vendor_ids) and (
                not self.product_ids or info.product_id in self.product_ids
            )
        return _contains(info.manufacturer, self.manufacturer) and _contains(
            info.product, self.product
        )

    def describe(self) -> str:
        if self.by_ids:
            vendors = "|".join(f"{v:04x}" for v in self.vendor_ids) or "*"
            products = "|".join(f"{p:04x}" for p in self.product_ids) or "*"
            return f"ids {vendors}:{products}"
        return f"manufacturer {self.manufacturer!r} and product {self.product!r}"


def _contains(actual: str, wanted: str) -> bool:
    return wanted.strip().casefold() in actual.strip().casefold()


def _listing(found: Iterable[HidDeviceInfo]) -> str:
    lines = [f"  {d.describe()}" for d in found]
    return "\n".join(lines) if lines else "  (no HID devices are connected)"


def find_device(backend: HidBackend, match: HidMatch, what: str) -> HidDeviceInfo:
    """The first connected device that matches; the error lists what is connected."""
    connected = backend.enumerate()
    for info in sorted(connected, key=lambda d: d.path):
        if match.matches(info):
            return info
    raise DeviceNotFoundError(
        f"no {what} found (looked for {match.describe()}); connected HID devices:\n"
        f"{_listing(connected)}\n"
        "Plug it in, or set `path`, or `vendor_id` and `product_id`, in [interface]."
    )


@dataclass(frozen=True, slots=True)
class ProbeResult:
    """A connected device and the description it matches; `accessible` for hidraw nodes."""

    device: str
    info: HidDeviceInfo
    accessible: bool


def probe(backend: HidBackend, names: Iterable[str] | None = None) -> list[ProbeResult]:
    """Connected devices matching the HID descriptions in `devices/` (or the named ones)."""
    matches = []
    for name in names if names is not None else devices.available():
        description = devices.load(name)
        match = HidMatch.from_protocol(description.protocol)
        if not match.empty:
            matches.append((description.name, match))
    found = []
    for info in backend.enumerate():
        for name, match in matches:
            if match.matches(info):
                found.append(ProbeResult(name, info, _accessible(info.path)))
    return found


def _accessible(path: str) -> bool:
    """False only for a device node this user cannot open read-write."""
    return not os.path.exists(path) or os.access(path, os.R_OK | os.W_OK)


def udev_rule(vendor_id: int, product_id: int) -> str:
    """The per-device rule that gives the logged-in user access, not every hidraw node."""
    return (
        f'SUBSYSTEM=="hidraw", ATTRS{{idVendor}}=="{vendor_id:04x}", '
        f'ATTRS{{idProduct}}=="{product_id:04x}", TAG+="uaccess"'
    )


def permission_hint(info: HidDeviceInfo) -> str:
    """What to do when a hidraw node is not readable: install the per-device rule."""
    return (
        f"permission denied for {info.describe()}; give your user access with a udev rule "
        f"in {UDEV_RULES_DIR}/70-assistio.rules:\n  {udev_rule(info.vendor_id, info.product_id)}"
        "\nthen run `sudo udevadm control --reload-rules && sudo udevadm trigger` and "
        "replug the device."
    )


# hidapi -----------------------------------------------------------------------------------


def _default_module() -> str:
    # The PyPI wheel builds `hid` over libusb on Linux, which detaches the kernel driver;
    # its `hidraw` module uses the kernel's hidraw nodes, as PROTOCOLS.md asks.
    return "hidraw" if sys.platform.startswith("linux") else "hid"


class _HidapiHandle:
    def __init__(self, device: Any) -> None:
        self._device = device
        self._closed = False

    def read(self, size: int, timeout_ms: int) -> bytes:
        if self._closed:
            raise OSError(errno.EBADF, "HID device is closed")
        return bytes(self._device.read(size, timeout_ms))

    def write(self, data: bytes) -> int:
        return int(self._device.write(data))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._device.close()


class HidapiBackend:
    """Real devices through the `hidapi` package, imported only when first used."""

    def __init__(self, module: str | None = None) -> None:
        self.module_name = module or _default_module()
        self._module: ModuleType | None = None

    def hid(self) -> ModuleType:
        if self._module is None:
            try:
                self._module = importlib.import_module(self.module_name)
            except ImportError:
                raise DeviceNotFoundError(
                    f"HID access needs the hidapi package (module {self.module_name!r}): "
                    "pip install hidapi"
                ) from None
        return self._module

    def enumerate(self) -> list[HidDeviceInfo]:
        return [_info(d) for d in self.hid().enumerate()]

    def open(self, path: str) -> HidHandle:
        hid = self.hid()
        device = hid.device()
        try:
            device.open_path(path.encode())
        except OSError as exc:
            raise self._open_error(path, device, exc) from None
        return _HidapiHandle(device)

    def _open_error(self, path: str, device: Any, exc: OSError) -> DeviceNotFoundError:
        detail = _error_text(device) or str(exc)
        connected = self.enumerate()
        info = next((d for d in connected if d.path == path), None)
        denied = exc.errno in (errno.EACCES, errno.EPERM) or "permission denied" in (
            detail.casefold()
        )
        if info is not None and (denied or not _accessible(path)):
            return DeviceNotFoundError(permission_hint(info))
        if info is None:
            return DeviceNotFoundError(
                f"HID device {path} is not connected; connected HID devices:\n"
                f"{_listing(connected)}"
            )
        return DeviceNotFoundError(f"cannot open HID device {info.describe()}: {detail}")


def _error_text(device: Any) -> str:
    try:
        return str(device.error() or "")
    except Exception:  # older hidapi builds have no error(); the OSError text remains
        return ""


def _info(d: Mapping[str, Any]) -> HidDeviceInfo:
    path = d.get("path", b"")
    return HidDeviceInfo(
        path=path.decode(errors="replace") if isinstance(path, bytes) else str(path),
        vendor_id=int(d.get("vendor_id") or 0),
        product_id=int(d.get("product_id") or 0),
        manufacturer=d.get("manufacturer_string") or "",
        product=d.get("product_string") or "",
        serial=d.get("serial_number") or "",
        interface_number=int(d.get("interface_number", -1)),
    )


# In-process virtual bus -------------------------------------------------------------------


class VirtualHidDevice:
    """An emulated device on the virtual bus: what it `send`s, every open handle reads."""

    def __init__(self, bus: InProcessBackend, info: HidDeviceInfo) -> None:
        self.info = info
        self._bus = bus
        self._cond = clock.Condition()
        self._handles: list[_VirtualHandle] = []
        self._written: deque[bytes] = deque(maxlen=QUEUE_LENGTH)
        self._plugged = True

    @property
    def plugged(self) -> bool:
        return self._plugged

    def send(self, report: bytes) -> None:
        """Deliver one input report to every open handle (none open: it is lost)."""
        with self._cond:
            if not self._plugged:
                raise OSError(errno.ENODEV, f"{self.info.path} is unplugged")
            for handle in self._handles:
                handle.queue.append(bytes(report))
            self._cond.notify_all()

    def take_written(self) -> list[bytes]:
        """Output reports the host wrote since the last call (e.g. LED commands)."""
        with self._cond:
            out = list(self._written)
            self._written.clear()
            return out

    def unplug(self) -> None:
        """Leave the bus: open handles fail on their next read, new opens fail."""
        with self._cond:
            self._plugged = False
            self._cond.notify_all()
        self._bus._remove(self)

    def _attach(self) -> _VirtualHandle:
        with self._cond:
            if not self._plugged:
                raise OSError(errno.ENODEV, f"{self.info.path} is unplugged")
            handle = _VirtualHandle(self)
            self._handles.append(handle)
            return handle

    def _detach(self, handle: _VirtualHandle) -> None:
        with self._cond:
            if handle in self._handles:
                self._handles.remove(handle)
            self._cond.notify_all()


class _VirtualHandle:
    def __init__(self, device: VirtualHidDevice) -> None:
        self.device = device
        self.queue: deque[bytes] = deque(maxlen=QUEUE_LENGTH)
        self.closed = False

    def read(self, size: int, timeout_ms: int) -> bytes:
        device = self.device
        timeout = None if timeout_ms < 0 else timeout_ms / 1000.0
        with device._cond:
            device._cond.wait_for(
                lambda: self.queue or self.closed or not device.plugged, timeout
            )
            if self.closed:
                raise OSError(errno.EBADF, "HID device is closed")
            if not device.plugged:
                raise OSError(errno.ENODEV, f"{device.info.path} was unplugged")
            return self.queue.popleft()[:size] if self.queue else b""

    def write(self, data: bytes) -> int:
        device = self.device
        with device._cond:
            if self.closed or not device.plugged:
                raise OSError(errno.ENODEV, f"{device.info.path} is not available")
            device._written.append(bytes(data))
            return len(data)

    def close(self) -> None:
        self.closed = True
        self.device._detach(self)


class InProcessBackend:
    """A virtual HID bus: emulators `plug` devices, drivers enumerate and open them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._devices: dict[str, VirtualHidDevice] = {}

    def plug(self, info: HidDeviceInfo) -> VirtualHidDevice:
        with self._lock:
            if info.path in self._devices:
                raise ValueError(f"a virtual HID device is already plugged at {info.path}")
            device = VirtualHidDevice(self, info)
            self._devices[info.path] = device
            return device

    def _remove(self, device: VirtualHidDevice) -> None:
        with self._lock:
            if self._devices.get(device.info.path) is device:
                del self._devices[device.info.path]

    def enumerate(self) -> list[HidDeviceInfo]:
        with self._lock:
            return [d.info for d in self._devices.values()]

    def open(self, path: str) -> HidHandle:
        with self._lock:
            device = self._devices.get(path)
        try:
            if device is None:
                raise OSError(errno.ENODEV, path)
            return device._attach()
        except OSError:
            raise DeviceNotFoundError(
                f"virtual HID device {path} is not plugged in; plugged devices:\n"
                f"{_listing(self.enumerate())}\n"
                "Start its emulator first (a [sim] table before the interface uses it)."
            ) from None


_BUS = InProcessBackend()


def virtual_bus() -> InProcessBackend:
    """The process-wide in-process bus shared by every emulator and driver."""
    return _BUS


def get_backend(name: BackendName) -> HidBackend:
    """`hidraw`: real devices through hidapi; `inprocess`: the virtual bus."""
    if name == "hidraw":
        return HidapiBackend()
    if name == "inprocess":
        return virtual_bus()
    raise ValueError(f"unknown HID backend {name!r} (hidraw or inprocess)")
