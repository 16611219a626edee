"""The dashboard server (port 29999): a welcome line, then one answer per command line.

Answers follow UR's textual style ("Robotmode: RUNNING", "Starting program", "Failed to
execute: Play"). Commands that would move or power the robot are refused in local
control; the wording of that refusal is not documented publicly (unverified).
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from assistio_sims.ur.controller import EmulatedController
from assistio_sims.ur.modes import RobotMode, RuntimeState, SafetyMode

__all__ = ["Dashboard"]

WELCOME = "Connected: Universal Robots Dashboard Server"
LOCAL_CONTROL = "Command is not allowed due to local control mode"
UNLOCK_REFUSED = (
    "Cannot unlock protective stop until 5s after occurrence. "
    "Always inspect cause of protective stop before unlocking"
)
_REMOTE_ONLY = frozenset({"power on", "brake release", "play", "unlock protective stop"})


class Dashboard:
    """Answers dashboard commands from the controller's state."""

    def __init__(
        self, controller: EmulatedController, *, polyscope_version: str, serial_number: str
    ) -> None:
        self.controller = controller
        self.polyscope_version = polyscope_version
        self.serial_number = serial_number
        c = controller
        self._commands: dict[str, Callable[[], str]] = {
            "polyscopeversion": lambda: f"URSoftware {self.polyscope_version}",
            "robotmode": lambda: f"Robotmode: {RobotMode(c.robot_mode).name}",
            "safetystatus": lambda: f"Safetystatus: {SafetyMode(c.safety_mode).name}",
            "safetymode": lambda: f"Safetymode: {SafetyMode(c.safety_mode).name}",
            "power on": lambda: "Powering on" if c.power_on() else "Failed to execute: power on",
            "power off": self._power_off,
            "brake release": lambda: (
                "Brake releasing" if c.brake_release() else "Failed to execute: brake release"
            ),
            "play": lambda: "Starting program" if c.play() else "Failed to execute: Play",
            "stop": lambda: "Stopped" if c.stop() else "Failed to execute: Stop",
            "pause": lambda: "Pausing program" if c.pause() else "Failed to execute: Pause",
            "is in remote control": lambda: str(c.remote_control).lower(),
            "programstate": self._program_state,
            "running": lambda: (
                f"Program running: {str(c.runtime_state == RuntimeState.PLAYING).lower()}"
            ),
            "unlock protective stop": lambda: (
                "Protective stop releasing" if c.unlock_protective_stop() else UNLOCK_REFUSED
            ),
            "close popup": lambda: "closing popup",
            "close safety popup": lambda: "closing safety popup",
            "get robot model": lambda: "UR5",
            "get serial number": lambda: self.serial_number,
            "get loaded program": self._loaded_program,
        }

    def answer(self, line: str) -> str:
        """The answer to one command line (without the newline)."""
        command = " ".join(line.strip().split())
        key = command.lower()
        if key in _REMOTE_ONLY and not self.controller.remote_control:
            return LOCAL_CONTROL
        handler = self._commands.get(key)
        return handler() if handler is not None else f"could not understand: '{command}'"

    def serve(self, conn: socket.socket) -> None:
        """One client: welcome, then answer each line until `quit` or the peer closes."""
        conn.sendall(f"{WELCOME}\n".encode())
        reader = conn.makefile("rb")
        for raw in reader:
            line = raw.decode("utf-8", "replace")
            if line.strip().lower() == "quit":
                conn.sendall(b"Disconnected\n")
                return
            conn.sendall(f"{self.answer(line)}\n".encode())

    def _power_off(self) -> str:
        self.controller.power_off()
        return "Powering off"

    def _program_state(self) -> str:
        c = self.controller
        state = {RuntimeState.PLAYING: "PLAYING", RuntimeState.PAUSED: "PAUSED"}.get(
            RuntimeState(c.runtime_state), "STOPPED"
        )
        name = c.program.name if c.program is not None else "<unnamed>"
        return f"{state} {name}"

    def _loaded_program(self) -> str:
        c = self.controller
        return f"Loaded program: {c.program.name}" if c.program else "No program loaded"
