"""One fixture per kind of device: every test in this folder runs for every pair.

A simulated pair runs with its emulator, its driver and the test itself on one
`SimulatedClock`, so the test's `clock.sleep()` is virtual time; a real-time pair runs
on the host's clock. Either way the tests wait and stamp only through `assistio.clock`.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from assistio.arm import Arm
from assistio.interface import Interface
from contract.pairs import ARM_PAIRS, INTERFACE_PAIRS, ArmPair, InterfacePair

#: The drivers' stage names: a fault message must name the device it comes from.
ARM_NAME = "arm-under-test"
INTERFACE_NAME = "interface-under-test"


def _on_its_clock(request: pytest.FixtureRequest, simulated: bool) -> None:
    """A simulated pair runs inside the `simulated_clock` fixture (tests/conftest.py)."""
    if simulated:
        request.getfixturevalue("simulated_clock")


@pytest.fixture(params=ARM_PAIRS, ids=[p.id for p in ARM_PAIRS])
def arm_pair(request: pytest.FixtureRequest) -> Iterator[ArmPair]:
    pair: ArmPair = request.param()
    _on_its_clock(request, pair.simulated)
    with pair.running():
        yield pair


@pytest.fixture
def arm(arm_pair: ArmPair) -> Iterator[Arm]:
    device = arm_pair.make_arm(ARM_NAME)
    try:
        yield device
    finally:
        device.close()


@pytest.fixture(params=INTERFACE_PAIRS, ids=[p.id for p in INTERFACE_PAIRS])
def interface_pair(request: pytest.FixtureRequest) -> Iterator[InterfacePair]:
    pair: InterfacePair = request.param()
    _on_its_clock(request, pair.simulated)
    with pair.running():
        yield pair


@pytest.fixture
def interface(interface_pair: InterfacePair) -> Iterator[Interface]:
    device = interface_pair.make_interface(INTERFACE_NAME)
    try:
        yield device
    finally:
        device.close()
