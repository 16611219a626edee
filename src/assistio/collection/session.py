"""A collection session with a real interface, in real time, on the terminal.

The task is ticked at the collection rate (120 Hz) with the interface's latest
sample, as the pipeline runner does, so the file has a regular time base whatever
rate the device reports at. An interface that stops reporting is a fault, not a
silent stretch of zeros in the training data.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from assistio.collection.recorder import Recorder
from assistio.collection.screen import AnsiScreen, render
from assistio.collection.task import CollectionTask
from assistio.errors import ConfigurationError, DeviceFault
from assistio.interface import Interface

#: A tick this late resets the schedule instead of replaying the missed ticks.
_MAX_LAG_S = 0.1


@dataclass
class RealTime:
    """The clock of a session; tests replace it to run without waiting."""

    now: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    #: A device silent this long (s) stops the session.
    stale_s: float = 1.0
    #: Screen redraws per second.
    draw_hz: float = 20.0


def channel_index(interface: Interface, channel: str | int) -> int:
    """The index of the normalised-pressure channel, by name or number."""
    channels = interface.info.channels
    if isinstance(channel, int):
        if not 0 <= channel < len(channels):
            raise ConfigurationError(f"channel {channel} out of range ({len(channels)} channels)")
        return channel
    if channel not in channels:
        raise ConfigurationError(
            f"the interface has no channel {channel!r} (it has: {', '.join(channels)})"
        )
    return channels.index(channel)


def run(
    interface: Interface,
    task: CollectionTask,
    recorder: Recorder,
    *,
    channel: int,
    screen: AnsiScreen | None = None,
    clock: RealTime | None = None,
) -> None:
    """Tick the task until it is done, recording every sample; interfaces stay open."""
    clock = clock or RealTime()
    period = 1.0 / task.settings.rate_hz
    start = clock.now()
    due = start
    last_seq, last_new = -1, start
    next_draw = start
    while not task.done:
        interface.check()
        sample = interface.read()
        now = clock.now()
        if sample.seq != last_seq:
            last_seq, last_new = sample.seq, now
        elif now - last_new > clock.stale_s:
            raise DeviceFault(
                f"{interface.name}: no samples for {clock.stale_s:g} s; is the device connected?"
            )
        pressure = float(sample.channels[channel])
        tick = task.step(now - start, pressure)
        recorder.add(now - start, pressure, tick)
        if screen is not None and now >= next_draw:
            screen.draw(render(task.view, task.thresholds, color=screen.color))
            next_draw = now + 1.0 / clock.draw_hz
        due += period
        delay = due - clock.now()
        if delay > 0:
            clock.sleep(delay)
        elif delay < -_MAX_LAG_S:
            due = clock.now()
    if screen is not None:
        screen.draw(render(task.view, task.thresholds, color=screen.color))
