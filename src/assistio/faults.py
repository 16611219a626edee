"""Errors in any thread reach the control loop, instead of dying silently."""

from __future__ import annotations

import threading
from types import TracebackType
from typing import Self

from assistio.errors import DeviceFault


class FaultMonitor:
    """Collects uncaught exceptions of every thread while installed; the loop polls it.

    Drivers that catch their own thread's errors re-raise them from `check()`; this
    catches the rest, through `threading.excepthook`.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._first: tuple[str, BaseException] | None = None
        self._previous = threading.excepthook

    def report(self, source: str, exc: BaseException) -> None:
        with self._lock:
            if self._first is None:
                self._first = (source, exc)

    @property
    def faulted(self) -> bool:
        return self._first is not None

    def raise_if_faulted(self) -> None:
        first = self._first
        if first is not None:
            source, exc = first
            raise DeviceFault(f"thread {source!r} died: {type(exc).__name__}: {exc}") from exc

    def _hook(self, args: threading.ExceptHookArgs) -> None:
        if args.exc_value is not None and not isinstance(args.exc_value, SystemExit):
            name = args.thread.name if args.thread else "unknown"
            self.report(name, args.exc_value)

    def __enter__(self) -> Self:
        self._previous = threading.excepthook
        threading.excepthook = self._hook
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        threading.excepthook = self._previous
