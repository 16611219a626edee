"""SIGINT and SIGTERM: how a run is stopped from outside, and the exit codes that say so.

A run, a study and a study's worker pool all handle the two the same way while they
work, and put back whatever was installed before; this is that one mechanism.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


def exit_code(signum: int) -> int:
    """130 for SIGINT, 143 for SIGTERM, as a shell reports a process they ended."""
    return EXIT_SIGTERM if signum == signal.SIGTERM else EXIT_SIGINT


def reason(signum: int) -> str:
    return f"interrupted by {signal.Signals(signum).name}"


@contextmanager
def handled(handler: Callable[[int], None]) -> Iterator[None]:
    """While the block runs, SIGINT and SIGTERM call `handler(signum)`.

    Only the main thread can install handlers; elsewhere the block runs with the
    process's handlers as they are.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        handler(signum)

    previous = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
