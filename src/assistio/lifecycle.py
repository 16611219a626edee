"""The device lifecycle: configure, activate, deactivate, close.

Learned from ros2_control: `configure` connects and reads only, `activate` allows
motion and seeds the command from the measured state, `deactivate` brings the device
to a safe stop, `close` is idempotent. Anything else raises `LifecycleError`.
"""

from __future__ import annotations

from enum import Enum
from types import TracebackType
from typing import Self

from assistio.errors import LifecycleError


class State(Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    CLOSED = "closed"


_ALLOWED = {
    ("configure", State.UNCONFIGURED): State.INACTIVE,
    ("activate", State.INACTIVE): State.ACTIVE,
    ("deactivate", State.ACTIVE): State.INACTIVE,
}


class Lifecycle:
    """State machine shared by interfaces and arms; subclasses implement the `_on_*` hooks."""

    name: str = "device"

    def __init__(self) -> None:
        self._state = State.UNCONFIGURED

    @property
    def state(self) -> State:
        return self._state

    def _transition(self, verb: str) -> State:
        try:
            return _ALLOWED[(verb, self._state)]
        except KeyError:
            raise LifecycleError(
                f"{self.name}: cannot {verb} while {self._state.value}"
            ) from None

    def configure(self) -> None:
        target = self._transition("configure")
        self._on_configure()
        self._state = target

    def activate(self) -> None:
        target = self._transition("activate")
        self._on_activate()
        self._state = target

    def deactivate(self) -> None:
        target = self._transition("deactivate")
        try:
            self._on_deactivate()
        finally:
            self._state = target

    def close(self) -> None:
        """Release the device from any state; a second call does nothing."""
        if self._state is State.CLOSED:
            return
        try:
            if self._state is State.ACTIVE:
                self.deactivate()
        finally:
            try:
                self._on_close()
            finally:
                self._state = State.CLOSED

    def require_active(self, what: str = "command") -> None:
        if self._state is not State.ACTIVE:
            raise LifecycleError(f"{self.name}: {what} while {self._state.value}, not active")

    def __enter__(self) -> Self:
        if self._state is State.UNCONFIGURED:
            self.configure()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # Hooks -----------------------------------------------------------------
    def _on_configure(self) -> None:
        """Connect and read; never move."""

    def _on_activate(self) -> None:
        """Allow motion; seed the command from the measured state."""

    def _on_deactivate(self) -> None:
        """Bring the device to a safe stop."""

    def _on_close(self) -> None:
        """Release every resource; must tolerate a partly configured device."""
