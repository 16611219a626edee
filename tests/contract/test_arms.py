"""The arm contract: what every arm driver does against its emulator, written once.

Every test runs for every pair in `pairs.ARM_PAIRS` and judges the driver by where the
emulated arm really is (the pair's world), never by what the driver says it sent.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from assistio import clock
from assistio.arm import Arm
from assistio.errors import AssistioError, LifecycleError
from assistio.lifecycle import State
from assistio.messages import ArmCommand, JointCommand
from contract.conftest import ARM_NAME
from contract.pairs import ArmPair

#: The pipeline period the tests command at, s.
TICK = 0.01


def drive(arm: Arm, pair: ArmPair, seconds: float) -> float:
    """Command the pair's motion every tick for `seconds`, checking the driver like a
    pipeline does; returns the time of the last command."""
    end = clock.now() + seconds
    while True:
        last = clock.now()
        arm.write(pair.motion())
        arm.check()
        clock.sleep(TICK)
        if clock.now() >= end:
            return last


def watch(pair: ArmPair, seconds: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """The emulated arm's (t, q, dq) every millisecond for `seconds`."""
    samples = []
    end = clock.now() + seconds
    while clock.now() < end:
        state = pair.world.state()
        samples.append((clock.now(), state.q.copy(), state.dq.copy()))
        clock.sleep(0.001)
    return samples


def first_fault(arm: Arm, seconds: float) -> AssistioError:
    """Read and check the arm every tick until it reports a fault, as the runner does."""
    end = clock.now() + seconds
    while clock.now() < end:
        try:
            arm.read()
            arm.check()
        except AssistioError as exc:
            return exc
        clock.sleep(TICK)
    raise AssertionError(f"no fault reported within {seconds} s")


def bring_to(arm: Arm, pair: ArmPair, state: str) -> None:
    """Take a fresh arm to `state`: unconfigured, inactive, deactivated (inactive after
    moving), active (moving), error (link cut while moving), or closed."""
    if state == "unconfigured":
        return
    if state == "closed":
        arm.close()
        return
    arm.configure()
    if state == "inactive":
        return
    arm.activate()
    drive(arm, pair, 0.1)
    if state == "deactivated":
        arm.deactivate()
    elif state == "error":
        pair.disconnect()
        first_fault(arm, 2.0)


# Configure and activate ---------------------------------------------------------------------


def test_configure_connects_and_reads_but_never_moves(arm: Arm, arm_pair: ArmPair) -> None:
    before = arm_pair.world.state().q.copy()
    arm.configure()
    assert arm.state is State.INACTIVE
    first = arm.read()
    np.testing.assert_allclose(first.q, before, atol=1e-5)  # float32 on some wires
    assert np.all(np.isfinite(first.dq)) and np.abs(first.dq).max() < 1e-6
    clock.sleep(0.2)
    later = arm.read()
    assert later.t > first.t  # a live state, not one read at configure
    np.testing.assert_array_equal(arm_pair.world.state().q, before)
    assert arm_pair.at_rest()


def test_activate_holds_the_measured_pose(arm: Arm, arm_pair: ArmPair) -> None:
    arm.configure()
    q = arm_pair.world.state().q.copy()
    arm.activate()
    assert arm.state is State.ACTIVE
    for _, q_seen, dq_seen in watch(arm_pair, 0.2):  # nothing written: hold still
        np.testing.assert_array_equal(dq_seen, 0.0)
        np.testing.assert_allclose(q_seen, q, atol=1e-9)
    np.testing.assert_allclose(arm.read().dq, 0.0, atol=1e-6)
    drive(arm, arm_pair, 0.2)  # and commands then move it
    moved = arm_pair.world.state().q - q
    assert np.abs(moved).max() > 0.5 * 0.2 * max(np.abs(arm_pair.velocity))


# Commands outside ACTIVE --------------------------------------------------------------------


@pytest.mark.parametrize("state", ["unconfigured", "inactive", "deactivated", "closed"])
def test_any_command_outside_active_raises_and_moves_nothing(
    arm: Arm, arm_pair: ArmPair, state: str
) -> None:
    bring_to(arm, arm_pair, state)
    clock.sleep(arm_pair.stop_bound(arm))
    q = arm_pair.world.state().q.copy()
    stop = ArmCommand.stop_now(clock.now(), len(arm_pair.velocity), "test")
    for command in (arm_pair.motion(), stop):
        with pytest.raises(LifecycleError, match=rf"^{ARM_NAME}: write while .*not active"):
            arm.write(command)
    clock.sleep(0.1)
    np.testing.assert_array_equal(arm_pair.world.state().q, q)
    assert arm_pair.at_rest()


def test_a_command_in_error_raises(arm: Arm, arm_pair: ArmPair) -> None:
    bring_to(arm, arm_pair, "error")
    with pytest.raises(LifecycleError, match=rf"^{ARM_NAME}: write while in error"):
        arm.write(arm_pair.motion())
    with pytest.raises(LifecycleError, match=rf"^{ARM_NAME}: cannot activate while in error"):
        arm.activate()


@pytest.mark.parametrize(
    "values",
    [lambda v: np.full_like(v, np.nan), lambda v: np.full_like(v, np.inf), lambda v: v[:-1]],
    ids=["nan", "inf", "one-short"],
)
def test_a_malformed_command_is_refused_and_never_reaches_the_arm(
    arm: Arm, arm_pair: ArmPair, values: Callable[[np.ndarray], np.ndarray]
) -> None:
    bring_to(arm, arm_pair, "active")
    good = arm_pair.motion()
    assert good.joint is not None
    bad = ArmCommand(joint=JointCommand(good.joint.t, values(good.joint.values)))
    with pytest.raises(ValueError, match=rf"^{ARM_NAME}: "):
        arm.write(bad)
    assert arm.state is State.ACTIVE  # a caller's mistake, not a device fault
    samples = watch(arm_pair, arm_pair.stop_bound(arm) + 0.1)
    assert all(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) for _, q, dq in samples)
    assert arm_pair.at_rest()  # the last good command expired; the bad one never ran


# Stale commands -----------------------------------------------------------------------------


def test_a_command_sent_before_deactivate_is_never_executed_after_reactivate(
    arm: Arm, arm_pair: ArmPair
) -> None:
    arm.command_timeout = 1.0  # a replayed command would still be fresh
    arm.configure()
    arm.activate()
    drive(arm, arm_pair, 0.2)
    assert not arm_pair.at_rest()
    arm.write(arm_pair.motion())  # the last command, fresh at the deactivate
    arm.deactivate()
    clock.sleep(arm_pair.stop_bound(arm))
    assert arm_pair.at_rest()
    stopped = arm_pair.world.state().q.copy()
    arm.activate()
    for _, q_seen, dq_seen in watch(arm_pair, 0.3):
        np.testing.assert_array_equal(dq_seen, 0.0)
        np.testing.assert_allclose(q_seen, stopped, atol=1e-9)


def test_stream_loss_stops_the_arm_within_the_bound(arm: Arm, arm_pair: ArmPair) -> None:
    arm.command_timeout = 0.05
    arm.configure()
    arm.activate()
    last = drive(arm, arm_pair, 0.3)
    bound = arm_pair.stop_bound(arm)
    samples = watch(arm_pair, bound + 0.2)  # nothing written any more
    moving = [t for t, _, dq in samples if np.any(dq)]
    assert samples[-1][0] - last > bound
    assert not moving or moving[-1] - last <= bound, (
        f"still moving {moving[-1] - last:.3f} s after the last command (bound {bound:.3f} s)"
    )
    assert arm.state is State.ACTIVE  # a silent pipeline is no fault: the arm just holds
    arm.check()


# Faults ---------------------------------------------------------------------------------------


def test_disconnect_is_a_one_line_fault_naming_the_device(arm: Arm, arm_pair: ArmPair) -> None:
    bring_to(arm, arm_pair, "active")
    arm_pair.disconnect()
    fault = first_fault(arm, 2.0)
    message = str(fault)
    assert not isinstance(fault, LifecycleError), message
    assert "\n" not in message and message.startswith(f"{ARM_NAME}: "), message
    assert arm.state is State.ERROR and arm.error is fault
    with pytest.raises(type(fault)):
        arm.check()  # reported until recovered
    clock.sleep(arm_pair.stop_bound(arm))
    assert arm_pair.at_rest()


def test_recover_after_the_link_is_back_allows_motion_again(arm: Arm, arm_pair: ArmPair) -> None:
    bring_to(arm, arm_pair, "error")
    clock.sleep(arm_pair.stop_bound(arm))  # at rest, and so read the same everywhere
    arm_pair.reconnect()
    arm.recover()
    assert (arm.state, arm.error) == (State.INACTIVE, None)
    arm.check()
    np.testing.assert_allclose(arm.read().q, arm_pair.world.state().q, atol=1e-5)
    arm.activate()
    before = arm_pair.world.state().q.copy()
    drive(arm, arm_pair, 0.2)
    assert np.abs(arm_pair.world.state().q - before).max() > 0.0
    arm.deactivate()


# Close ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "state", ["unconfigured", "inactive", "active", "deactivated", "error", "closed"]
)
def test_close_works_from_every_state_and_twice(arm: Arm, arm_pair: ArmPair, state: str) -> None:
    bring_to(arm, arm_pair, state)
    arm.close()
    arm.close()
    assert (arm.state, arm.error) == (State.CLOSED, None)
    with pytest.raises(LifecycleError, match=rf"^{ARM_NAME}: read while closed"):
        arm.read()
    clock.sleep(arm_pair.stop_bound(arm))
    assert arm_pair.at_rest()
