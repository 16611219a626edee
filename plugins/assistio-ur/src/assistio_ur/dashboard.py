"""The dashboard server (port 29999): one text line per command, one line per reply.

The driver uses it only for what RTDE cannot do: power, brakes, remote control and
the names of the robot and safety modes for the operator's error message.
"""

from __future__ import annotations

import socket

from assistio.errors import DeviceFault, DeviceNotFoundError, ProtocolError
from assistio_ur.faults import LocalControl

__all__ = ["Dashboard"]

_MAX_LINE = 4096


class Dashboard:
    """A dashboard connection; the welcome line is read on connect."""

    def __init__(self, host: str, port: int, *, timeout: float = 2.0) -> None:
        self.address = f"{host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise DeviceNotFoundError(
                f"UR dashboard server at {self.address}: {exc}; check the address and that "
                "the dashboard server is enabled (Settings > Security > Services)"
            ) from None
        self._file = self._sock.makefile("rb")
        self.welcome = self._line()
        if "dashboard" not in self.welcome.lower():
            self.close()
            raise ProtocolError(f"{self.address} is not a UR dashboard server: {self.welcome!r}")

    def command(self, text: str) -> str:
        """Send one command and return its reply line; a refusal raises DeviceFault."""
        try:
            self._sock.sendall(text.encode("ascii") + b"\n")
        except OSError as exc:
            raise DeviceFault(f"UR dashboard at {self.address}: {exc}") from None
        reply = self._line()
        lowered = reply.lower()
        if lowered.startswith(("failed", "could not understand")):
            raise DeviceFault(f"UR dashboard at {self.address}: {text!r}: {reply}")
        return reply

    def robot_mode(self) -> str:
        """E.g. RUNNING, IDLE, POWER_OFF."""
        return self._value("robotmode")

    def safety_status(self) -> str:
        """E.g. NORMAL, PROTECTIVE_STOP, ROBOT_EMERGENCY_STOP."""
        return self._value("safetystatus")

    def is_in_remote_control(self) -> bool:
        return self.command("is in remote control").strip().lower() == "true"

    def require_remote_control(self) -> None:
        """Raise `LocalControl` with the pendant setting to change."""
        if not self.is_in_remote_control():
            raise LocalControl(
                f"UR controller at {self.address} is in local control, so it ignores the "
                "driver's program: select Remote Control on the pendant (top right, enabled "
                "under Settings > System > Remote Control)"
            )

    def power_on(self) -> None:
        self.command("power on")

    def brake_release(self) -> None:
        self.command("brake release")

    def play(self) -> None:
        self.command("play")

    def stop(self) -> None:
        self.command("stop")

    def close(self) -> None:
        self._file.close()
        self._sock.close()

    def _value(self, query: str) -> str:
        """`Robotmode: RUNNING` -> `RUNNING`."""
        reply = self.command(query)
        _, sep, value = reply.partition(":")
        if not sep:
            raise ProtocolError(f"UR dashboard at {self.address}: {query!r}: reply {reply!r}")
        return value.strip().upper()

    def _line(self) -> str:
        try:
            raw = self._file.readline(_MAX_LINE)
        except OSError as exc:
            raise DeviceFault(f"UR dashboard at {self.address}: {exc}") from None
        if not raw:
            raise DeviceFault(f"UR dashboard at {self.address} closed the connection")
        return raw.decode("utf-8", "replace").strip()
