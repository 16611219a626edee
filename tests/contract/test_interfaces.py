"""The interface contract: the part of the arm contract that applies to an input device.

An interface commands nothing, so what it owes the pipeline is a lifecycle, samples
whose timestamps stop advancing when the device goes quiet (so the safety stage sees
them age), a one-line fault when it is unplugged, and a close that always works.
"""

from __future__ import annotations

import numpy as np
import pytest

from assistio import clock
from assistio.errors import AssistioError, LifecycleError
from assistio.interface import Interface
from assistio.lifecycle import State
from assistio.messages import InterfaceSample
from contract.conftest import INTERFACE_NAME
from contract.pairs import InterfacePair

#: Long enough for several samples of any interface.
SETTLE = 0.1


def fresh_sample(interface: Interface, after: float, seconds: float = 1.0) -> InterfaceSample:
    """The first sample stamped later than `after`."""
    end = clock.now() + seconds
    while (sample := interface.read()).t <= after:
        assert clock.now() < end, f"no sample newer than {after} within {seconds} s"
        clock.sleep(0.001)
    return sample


def first_fault(interface: Interface, seconds: float = 1.0) -> AssistioError:
    end = clock.now() + seconds
    while clock.now() < end:
        try:
            interface.read()
            interface.check()
        except AssistioError as exc:
            return exc
        clock.sleep(0.001)
    raise AssertionError(f"no fault reported within {seconds} s")


def bring_to(interface: Interface, pair: InterfacePair, state: str) -> None:
    if state == "closed":
        interface.close()
    if state in ("unconfigured", "closed"):
        return
    interface.configure()
    if state in ("active", "deactivated"):
        interface.activate()
    if state == "deactivated":
        interface.deactivate()
    if state == "error":
        pair.disconnect()
        first_fault(interface)


def test_samples_are_read_once_configured_and_in_every_state_after(
    interface: Interface,
) -> None:
    assert interface.info.channels and interface.info.rate_hz > 0  # known before connecting
    with pytest.raises(LifecycleError, match=rf"^{INTERFACE_NAME}: read while unconfigured"):
        interface.read()
    interface.configure()
    start = clock.now()
    sample = fresh_sample(interface, start)
    assert sample.channels.shape == (len(interface.info.channels),)
    assert np.all(np.isfinite(sample.channels)) and sample.t <= clock.now()
    interface.activate()
    newer = fresh_sample(interface, sample.t)
    assert newer.seq > sample.seq
    interface.deactivate()
    fresh_sample(interface, newer.t)
    assert interface.state is State.INACTIVE
    interface.check()


def test_a_quiet_device_leaves_the_sample_aging(
    interface: Interface, interface_pair: InterfacePair
) -> None:
    interface.configure()
    interface.activate()
    fresh_sample(interface, clock.now())
    interface_pair.stall(0.3)
    clock.sleep(SETTLE)  # what was in flight has arrived
    held = interface.read()
    clock.sleep(0.15)
    still = interface.read()
    assert (still.t, still.seq) == (held.t, held.seq)
    assert clock.now() - still.t >= 0.15  # so the safety stage sees it age
    interface.check()  # quiet is no fault
    clock.sleep(0.1)
    fresh_sample(interface, held.t)  # and it comes back by itself


def test_unplug_is_a_one_line_fault_naming_the_device_and_recover_reads_again(
    interface: Interface, interface_pair: InterfacePair
) -> None:
    bring_to(interface, interface_pair, "active")
    interface_pair.disconnect()
    fault = first_fault(interface)
    message = str(fault)
    assert not isinstance(fault, LifecycleError), message
    assert "\n" not in message and message.startswith(f"{INTERFACE_NAME}: "), message
    assert interface.state is State.ERROR and interface.error is fault
    with pytest.raises(type(fault)):
        interface.check()
    with pytest.raises(LifecycleError, match="cannot activate while in error"):
        interface.activate()
    interface_pair.reconnect()
    interface.recover()
    assert (interface.state, interface.error) == (State.INACTIVE, None)
    interface.activate()
    fresh_sample(interface, clock.now())
    interface.check()


@pytest.mark.parametrize(
    "state", ["unconfigured", "inactive", "active", "deactivated", "error", "closed"]
)
def test_close_works_from_every_state_and_twice(
    interface: Interface, interface_pair: InterfacePair, state: str
) -> None:
    bring_to(interface, interface_pair, state)
    interface.close()
    interface.close()
    assert (interface.state, interface.error) == (State.CLOSED, None)
    with pytest.raises(LifecycleError, match=rf"^{INTERFACE_NAME}: read while closed"):
        interface.read()
