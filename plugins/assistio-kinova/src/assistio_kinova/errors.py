"""The SDK's return codes as driver errors, from one table.

Every SDK call returns an int; NO_ERROR_KINOVA (1) is success. The kind of error
says what a user can do about it: no device (connect, udev, install), the arm
failing (a fault: stop and look), or the API used against its contract (a driver
or SDK version problem). A code missing from the table is still reported, by number.
"""

from __future__ import annotations

from assistio.errors import AssistioError, DeviceFault, DeviceNotFoundError, ProtocolError

__all__ = [
    "CODES",
    "NO_ERROR_KINOVA",
    "KinovaDeviceFault",
    "KinovaDeviceNotFound",
    "KinovaError",
    "KinovaProtocolError",
    "check",
    "error_for",
]

NO_ERROR_KINOVA = 1

_UDEV_HINT = (
    "is the arm powered and plugged in, and may this user open it "
    "(Kinova's udev rule in /etc/udev/rules.d)?"
)


class KinovaError(AssistioError):
    """An SDK call returned an error code; `code` and `code_name` say which."""

    def __init__(
        self, function: str, code: int, code_name: str, meaning: str, device: str = ""
    ) -> None:
        self.function = function
        self.code = code
        self.code_name = code_name
        self.meaning = meaning
        where = f"{device}: " if device else ""
        super().__init__(
            f"{where}Kinova SDK {function}() returned {code} ({code_name}): {meaning}"
        )


class KinovaDeviceNotFound(KinovaError, DeviceNotFoundError):
    """No arm, no permission, or a missing part of the SDK install."""


class KinovaDeviceFault(KinovaError, DeviceFault):
    """The arm or its link failed or refused a command."""


class KinovaProtocolError(KinovaError, ProtocolError):
    """The API was called against its contract (parameters, order, version)."""


_N, _F, _P = KinovaDeviceNotFound, KinovaDeviceFault, KinovaProtocolError

#: code -> (name, meaning, error class); names and meanings from Kinova's public API docs.
CODES: dict[int, tuple[str, str, type[KinovaError]]] = {
    666: ("UNKNOWN_ERROR", "an error of unknown origin", _F),
    1001: ("ERROR_LOAD_USB_LIBRARY", "cannot load the USB library (is libusb installed?)", _N),
    1002: ("ERROR_OPEN_METHOD", "the USB library has no Open method", _P),
    1003: ("ERROR_WRITE_METHOD", "the USB library has no Write method", _P),
    1004: ("ERROR_READ_METHOD", "the USB library has no Read method", _P),
    1005: ("ERROR_READ_INT_METHOD", "the USB library has no Read Int method", _P),
    1006: ("ERROR_FREE_LIBRARY", "the USB library has no Free Library method", _P),
    1007: ("ERROR_JACO_CONNECTION", "the USB connection to the arm failed", _F),
    1008: ("ERROR_CLAIM_INTERFACE", f"cannot claim the USB interface: {_UDEV_HINT}", _N),
    1009: ("ERROR_UNKNOWN_DEVICE", "unknown type of device", _P),
    1010: ("ERROR_NOT_INITIALIZED", "the function is used before its initialisation", _P),
    1011: ("ERROR_LIBUSB_NO_DEVICE", f"the USB library finds no device: {_UDEV_HINT}", _N),
    1012: ("ERROR_LIBUSB_BUSY", "the USB library is busy", _F),
    1013: ("ERROR_LIBUSB_NOT_SUPPORTED", "not supported by the installed USB library", _P),
    1014: ("ERROR_SENDPACKET_UNKNOWN", "unknown error while sending a packet", _F),
    1015: ("ERROR_NO_DEVICE_FOUND", f"cannot find the requested device: {_UDEV_HINT}", _N),
    1016: ("ERROR_OPERATION_INCOMPLETED", "the operation was not entirely completed", _F),
    1017: ("ERROR_RS485_INVALID_HANDLE", "invalid RS-485 handle", _P),
    1018: ("ERROR_RS485_IO_PENDING", "an RS-485 I/O operation is still pending", _F),
    1019: ("ERROR_RS485_NOT_ENOUGH_MEMORY", "not enough memory for the RS-485 operation", _F),
    1020: ("ERROR_RS485_TIMEOUT", "the RS-485 operation timed out", _F),
    1021: ("ERROR_FUNCTION_NOT_ACCESSIBLE", "the function is not available in this context", _P),
    1022: ("ERROR_COMM_TIMEOUT", "the arm did not answer in time", _F),
    2001: ("ERROR_INIT_API", f"cannot initialise the API: {_UDEV_HINT}", _N),
    2002: ("ERROR_LOAD_COMM_DLL", "cannot load the SDK's communication layer library", _N),
    2003: ("JACO_NACK_FIRST", "the arm refused the first packet of a command", _F),
    2004: ("JACO_COMM_FAILED", "communication with the arm failed", _F),
    2005: ("JACO_NACK_NORMAL", "the arm refused a packet of a command", _F),
    2006: ("ERROR_INIT_COMM_METHOD", "the communication layer has no Init method", _P),
    2007: ("ERROR_CLOSE_METHOD", "the communication layer has no Close method", _P),
    2008: ("ERROR_GET_DEVICE_COUNT_METHOD", "the communication layer has no GetDeviceCount", _P),
    2009: ("ERROR_SEND_PACKET_METHOD", "the communication layer has no SendPacket", _P),
    2010: ("ERROR_SET_ACTIVE_DEVICE_METHOD", "the communication layer has no SetActiveDevice", _P),
    2011: ("ERROR_GET_DEVICES_LIST_METHOD", "the communication layer has no GetDevices", _P),
    2012: ("ERROR_SEMAPHORE_FAILED", "cannot initialise the system semaphore", _F),
    2013: ("ERROR_SCAN_FOR_NEW_DEVICE", "the communication layer has no ScanForNewDevice", _P),
    2014: ("ERROR_GET_ACTIVE_DEVICE_METHOD", "the communication layer has no GetActiveDevice", _P),
    2015: ("ERROR_OPEN_RS485_ACTIVATE", "the communication layer has no RS485_Activate", _P),
    2100: ("ERROR_INVALID_PARAM", "a parameter of the function is invalid", _P),
    2101: ("ERROR_API_NOT_INITIALIZED", "the API is not initialised (InitAPI first)", _P),
    2102: ("ERROR_INIT_DATA_STRUCTURES_METHOD", "no InitDataStructure in the comm layer", _P),
    2200: ("ERROR_UNKNOWN_DEVICE", "the API does not recognise the device", _P),
    9999: ("ERROR_NACK_RECEIVED", "the arm answered the command with a NACK", _F),
}


def error_for(function: str, code: int, device: str = "") -> KinovaError:
    """The driver error for a failed call of `device`'s SDK; an unknown code is a fault
    named by its number."""
    name, meaning, kind = CODES.get(code, (f"unknown code {code}", "not in the SDK's list", _F))
    return kind(function, code, name, meaning, device)


def check(function: str, code: int, device: str = "") -> None:
    """Raise the driver error unless `code` is NO_ERROR_KINOVA."""
    if code != NO_ERROR_KINOVA:
        raise error_for(function, code, device)
