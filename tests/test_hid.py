"""HID access: the in-process bus, device matching, probing, and hidapi's error mapping.

There is no /dev/hidraw here, so the hidapi backend runs against a fake `hid` module
that behaves as hidapi does (bytes paths, dict enumeration, OSError on failure). The
bus's waits follow `assistio.clock`, so its timeouts are checked on the simulated clock.
"""

from __future__ import annotations

import errno
import sys
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import pytest

from assistio import cli, clock, hid
from assistio.clock import SimulatedClock
from assistio.errors import DeviceNotFoundError

BREEZE = hid.HidDeviceInfo(
    "inprocess:test-breeze", 0, 0, "Origin Instruments Corp.", "Sip/Puff Breeze"
)


@pytest.fixture
def plugged() -> Iterator[hid.VirtualHidDevice]:
    device = hid.virtual_bus().plug(BREEZE)
    yield device
    if device.plugged:
        device.unplug()


# In-process bus ----------------------------------------------------------------------------


def test_reports_reach_every_open_handle_in_order(plugged: hid.VirtualHidDevice) -> None:
    bus = hid.get_backend("inprocess")
    assert BREEZE in bus.enumerate()
    a, b = bus.open(BREEZE.path), bus.open(BREEZE.path)
    plugged.send(b"\x00\x01\x01")
    plugged.send(b"\x00\x02\x02")
    assert [a.read(64, 10), a.read(64, 10)] == [b"\x00\x01\x01", b"\x00\x02\x02"]
    assert b.read(2, 10) == b"\x00\x01"  # cut to the read size, as hidraw does
    a.close()
    a.close()  # idempotent
    with pytest.raises(OSError):
        a.read(64, 10)
    assert b.write(b"\x04\x01") == 2
    assert plugged.take_written() == [b"\x04\x01"]
    b.close()


def after(seconds: float, action: Callable[..., object], *args: object) -> clock.Thread:
    """Call `action(*args)` `seconds` from now on the clock, from a thread of its own."""

    def run() -> None:
        clock.sleep(seconds)
        action(*args)

    thread = clock.Thread(target=run, name="after", daemon=True)
    thread.start()
    return thread


def test_a_read_times_out_empty_and_wakes_for_a_report(
    plugged: hid.VirtualHidDevice, simulated_clock: SimulatedClock
) -> None:
    handle = hid.virtual_bus().open(BREEZE.path)
    start = clock.now()
    assert handle.read(64, 30) == b""
    assert clock.now() - start == pytest.approx(0.03, abs=1e-12)
    sender = after(0.02, plugged.send, b"\x00\x05\x05")
    assert handle.read(64, 2000) == b"\x00\x05\x05"
    assert clock.now() - start == pytest.approx(0.05, abs=1e-12)  # woken by the report
    sender.join()
    handle.close()


def test_unplug_fails_blocked_reads_at_once_and_new_opens(
    plugged: hid.VirtualHidDevice, simulated_clock: SimulatedClock
) -> None:
    handle = hid.virtual_bus().open(BREEZE.path)
    unplugger = after(0.02, plugged.unplug)
    start = clock.now()
    with pytest.raises(OSError) as raised:
        handle.read(64, 2000)
    assert clock.now() - start == pytest.approx(0.02, abs=1e-12)  # not the read's 2 s
    assert raised.value.errno == errno.ENODEV
    unplugger.join()
    assert BREEZE not in hid.virtual_bus().enumerate()
    with pytest.raises(DeviceNotFoundError, match="not plugged in"):
        hid.virtual_bus().open(BREEZE.path)
    with pytest.raises(OSError):
        plugged.send(b"\x00\x00\x00")


def test_a_path_can_be_plugged_only_once(plugged: hid.VirtualHidDevice) -> None:
    with pytest.raises(ValueError, match="already plugged"):
        hid.virtual_bus().plug(BREEZE)


# Matching and probing ----------------------------------------------------------------------


def test_match_by_strings_unless_ids_are_known() -> None:
    by_strings = hid.HidMatch(manufacturer="origin instruments corp.", product="Breeze")
    assert by_strings.matches(BREEZE)
    assert not by_strings.matches(hid.HidDeviceInfo("x", 0, 0, "Origin", "Breeze"))
    by_ids = hid.HidMatch((0x046D, 0x256F), (0xC626,))
    assert by_ids.matches(hid.HidDeviceInfo("y", 0x256F, 0xC626))
    assert not by_ids.matches(BREEZE)
    assert not hid.HidMatch().matches(BREEZE)
    described = hid.HidMatch.from_protocol({"vendor_id": 0, "product_id": 0, "product": "B"})
    assert not described.by_ids and described.product == "B"
    assert hid.HidMatch.from_protocol({"vendor_id": [1, 2], "product_id": 3}).vendor_ids == (1, 2)


def test_find_device_lists_what_is_connected(plugged: hid.VirtualHidDevice) -> None:
    bus = hid.virtual_bus()
    assert hid.find_device(bus, hid.HidMatch(product="breeze"), "Breeze") == BREEZE
    with pytest.raises(DeviceNotFoundError) as raised:
        hid.find_device(bus, hid.HidMatch((0x046D,), (0xC626,)), "SpaceNavigator")
    message = str(raised.value)
    assert "no SpaceNavigator found" in message and "046d:c626" in message
    assert BREEZE.path in message and "vendor_id" in message


def test_probe_finds_devices_of_the_descriptions(plugged: hid.VirtualHidDevice) -> None:
    (result,) = hid.probe(hid.virtual_bus())
    assert result.device == "breeze" and result.info == BREEZE and result.accessible
    assert hid.probe(hid.virtual_bus(), names=["generic-6dof"]) == []


# hidapi, faked -----------------------------------------------------------------------------


class FakeDevice:
    """hidapi's `hid.device`: opening a listed path works unless it is `denied`."""

    def __init__(self, module: FakeHid) -> None:
        self.module = module
        self.last_error = ""
        self.reads: list[list[int]] = [[0, 5, 5], []]

    def open_path(self, path: bytes) -> None:
        if path in self.module.denied:
            self.last_error = f"Failed to open '{path.decode()}': Permission denied"
            raise OSError("open failed")
        if path not in [d["path"] for d in self.module.devices]:
            self.last_error = "No such file or directory"
            raise OSError("open failed")

    def error(self) -> str:
        return self.last_error

    def read(self, size: int, timeout_ms: int = 0) -> list[int]:
        if not self.reads:
            raise OSError("read error")
        return self.reads.pop(0)[:size]

    def write(self, data: bytes) -> int:
        return len(data)

    def close(self) -> None:
        self.module.closed += 1


class FakeHid(ModuleType):
    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.devices: list[dict[str, Any]] = [
            {
                "path": b"/dev/hidraw-fake0",
                "vendor_id": 0x1234,
                "product_id": 0xABCD,
                "manufacturer_string": "Origin Instruments Corp.",
                "product_string": "Breeze",
                "serial_number": "",
                "interface_number": 0,
            },
            {
                "path": b"/dev/hidraw-fake1",
                "vendor_id": 0x046D,
                "product_id": 0xC52B,
                "manufacturer_string": "Logitech",
                "product_string": "USB Receiver",
                "serial_number": None,
                "interface_number": 2,
            },
        ]
        self.denied: set[bytes] = set()
        self.closed = 0

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict[str, Any]]:
        return [dict(d) for d in self.devices]

    def device(self) -> FakeDevice:
        return FakeDevice(self)


@pytest.fixture
def fake_hid(monkeypatch: pytest.MonkeyPatch) -> FakeHid:
    fake = FakeHid("hid")
    for name in ("hid", "hidraw"):
        monkeypatch.setitem(sys.modules, name, fake)
    return fake


def test_hidapi_enumerates_and_reads(fake_hid: FakeHid) -> None:
    backend = hid.HidapiBackend("hid")
    infos = backend.enumerate()
    assert infos[0] == hid.HidDeviceInfo(
        "/dev/hidraw-fake0", 0x1234, 0xABCD, "Origin Instruments Corp.", "Breeze", "", 0
    )
    assert infos[1].serial == ""
    handle = backend.open("/dev/hidraw-fake0")
    assert handle.read(64, 10) == b"\x00\x05\x05"
    assert handle.read(64, 10) == b""
    with pytest.raises(OSError):
        handle.read(64, 10)  # hidapi raises once the device is gone
    assert handle.write(b"\x01") == 1
    handle.close()
    handle.close()
    assert fake_hid.closed == 1


def test_hidapi_permission_denied_gives_the_udev_rule(fake_hid: FakeHid) -> None:
    fake_hid.denied.add(b"/dev/hidraw-fake0")
    with pytest.raises(DeviceNotFoundError) as raised:
        hid.HidapiBackend("hid").open("/dev/hidraw-fake0")
    message = str(raised.value)
    assert (
        'SUBSYSTEM=="hidraw", ATTRS{idVendor}=="1234", ATTRS{idProduct}=="abcd", '
        'TAG+="uaccess"' in message
    )
    assert "/etc/udev/rules.d/" in message and "udevadm" in message


def test_hidapi_not_connected_lists_the_connected_devices(fake_hid: FakeHid) -> None:
    with pytest.raises(DeviceNotFoundError) as raised:
        hid.HidapiBackend("hid").open("/dev/hidraw9")
    message = str(raised.value)
    assert "/dev/hidraw9 is not connected" in message
    assert "046d:c52b Logitech USB Receiver" in message and "Breeze" in message


def test_hidapi_missing_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "hidraw", None)  # import now raises ImportError
    with pytest.raises(DeviceNotFoundError, match="pip install hidapi"):
        hid.HidapiBackend("hidraw").enumerate()


def test_hidapi_uses_the_hidraw_module_on_linux() -> None:
    expected = "hidraw" if sys.platform.startswith("linux") else "hid"
    assert hid.HidapiBackend().module_name == expected
    assert isinstance(hid.get_backend("hidraw"), hid.HidapiBackend)
    assert hid.get_backend("inprocess") is hid.virtual_bus()


# `assistio devices` ------------------------------------------------------------------------


def test_devices_lists_connected_breezes(
    fake_hid: FakeHid, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "breeze" in out and "/dev/hidraw-fake0 1234:abcd" in out
    assert "Logitech" not in out  # matches only, not every HID device


def test_devices_without_hidapi_prints_how_to_enable(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("hid", "hidraw"):
        monkeypatch.setitem(sys.modules, name, None)
    assert cli.main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "breeze" in out and "pip install hidapi" in out
