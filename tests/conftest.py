"""Fixtures for every test module."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from assistio import clock
from assistio.clock import SimulatedClock


@pytest.fixture
def simulated_clock() -> Iterator[SimulatedClock]:
    """Run the test, and every `assistio.clock.Thread` it starts, on virtual time.

    Its waits and stamps (`clock.sleep`, `clock.now`) are then exact and the same on
    every run, whatever the machine's load: what CI may assert on. Fixtures that start
    devices depend on this one, so that the devices stop before the clock is left.
    """
    with clock.use(SimulatedClock()) as simulated:
        yield simulated
