"""The safety stage on its own: limits, workspace, impedance, and everything it refuses.

Each refusal ends in a named stop (a `SafetyEvent` and a zero command), never an exception
and never an unlimited command: the cases of the core-contract issue are one test each.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from assistio import devices
from assistio.arm import ArmCapabilities, CommandMode
from assistio.config import SafetySection, Workspace
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import (
    ArmCommand,
    ArmState,
    GripperCommand,
    ImpedanceCommand,
    InterfaceSample,
    JointCommand,
    Pose,
    TrackedPose,
    Twist,
)
from assistio.safety import AgeLimits, SafetyStage

PERIOD = 0.01
Q = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
DESCRIPTION = devices.load("generic-6dof")
LIMITS = DESCRIPTION.limits
KIN = KinematicModel.from_device(DESCRIPTION)
AGES = AgeLimits(command=0.05, sample=0.05, state=0.05)


def stage(modes: set[CommandMode] | None = None, **safety: object) -> SafetyStage:
    caps = ArmCapabilities(
        "generic-6dof", 6, frozenset(modes or {CommandMode.JOINT_VELOCITY}), 500.0
    )
    s = SafetyStage(caps, DESCRIPTION, KIN, SafetySection(**safety), period=PERIOD, ages=AGES)
    s.reset()
    return s


def frame(t: float, q: np.ndarray = Q, dq: np.ndarray | None = None, **signals: object) -> Frame:
    state = ArmState(t, q, np.zeros(6) if dq is None else dq)
    f = Frame(t, 0, InterfaceSample(t, 0, np.zeros(6)), state)
    for name, value in signals.items():
        setattr(f, name, value)
    return f


def _followed(command: ArmCommand, state: ArmState) -> np.ndarray:
    """The joint velocity of an arm that executes `command` exactly."""
    if command.joint is not None and command.joint.mode == "velocity":
        return command.joint.values
    if command.twist is not None:
        return np.linalg.lstsq(KIN.jacobian(state.q), command.twist.values, rcond=None)[0]
    return state.dq


def run(s: SafetyStage, make: object, ticks: int, t0: float = 100.0, *,
        follow: bool = True) -> list:  # fmt: skip
    """Step `ticks` frames; with `follow`, the arm measures the joint velocity it was last
    sent (an ideal velocity arm; its position stays put)."""
    out = []
    for i in range(ticks):
        t = t0 + i * PERIOD
        f = make(t)  # type: ignore[operator]
        if follow and out:
            f.state = dataclasses.replace(f.state, dq=_followed(out[-1], f.state))
        command, _ = s.step(f, t, {})
        out.append(command)
    return out


def test_joint_velocity_is_clamped_to_the_device_limit_keeping_direction() -> None:
    s = stage(acceleration_scale=1.0)
    wanted = np.array([10.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    commands = run(s, lambda t: frame(t, joint=JointCommand(t, wanted)), 400)
    final = commands[-1].joint.values
    limit = np.asarray(LIMITS.joint_velocity)
    assert final[0] == pytest.approx(limit[0])
    assert final[1] / final[0] == pytest.approx(0.5)
    assert np.all(np.abs(final) <= limit + 1e-12)


def test_joint_acceleration_is_limited_per_tick() -> None:
    s = stage()
    wanted = np.array([1.0, 0, 0, 0, 0, 0])
    commands = run(s, lambda t: frame(t, joint=JointCommand(t, wanted)), 3)
    step = LIMITS.joint_acceleration[0] * PERIOD
    assert commands[0].joint.values[0] == pytest.approx(step)
    assert commands[1].joint.values[0] == pytest.approx(2 * step)


def test_velocity_scale_tightens_the_limit() -> None:
    s = stage(velocity_scale=0.5)
    wanted = np.array([10.0, 0, 0, 0, 0, 0])
    final = run(s, lambda t: frame(t, joint=JointCommand(t, wanted)), 400)[-1]
    assert final.joint.values[0] == pytest.approx(0.5 * LIMITS.joint_velocity[0])


def test_twist_through_ik_is_clamped_to_cartesian_limits() -> None:
    s = stage()
    wanted = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # far above the linear limit
    commands = run(s, lambda t: frame(t, twist=Twist(t, wanted)), 200)
    dq = commands[-1].joint.values
    linear = KIN.jacobian(Q)[:3] @ dq
    assert np.linalg.norm(linear) == pytest.approx(LIMITS.cartesian_linear_velocity, rel=0.02)
    assert linear[0] > 0 and abs(linear[1]) < 0.01 and abs(linear[2]) < 0.01


def test_native_twist_arm_gets_a_clamped_twist() -> None:
    s = stage({CommandMode.TWIST})
    wanted = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 50.0])
    command = run(s, lambda t: frame(t, twist=Twist(t, wanted)), 500)[-1]
    assert command.joint is None
    assert command.twist.values[5] == pytest.approx(LIMITS.cartesian_angular_velocity)
    first = run(stage({CommandMode.TWIST}), lambda t: frame(t, twist=Twist(t, wanted)), 1)[0]
    assert first.twist.values[5] == pytest.approx(LIMITS.cartesian_angular_acceleration * PERIOD)


def test_workspace_box_stops_outward_motion_but_allows_return() -> None:
    p = KIN.forward(Q).translation
    box = Workspace(min=tuple(p - 0.5), max=(p[0] + 0.001, p[1] + 0.5, p[2] + 0.5))
    s = stage(workspace=box)
    out = run(s, lambda t: frame(t, twist=Twist(t, np.array([0.2, 0, 0, 0, 0, 0]))), 50)
    for command in out:
        step = KIN.jacobian(Q)[:3] @ command.joint.values * PERIOD
        assert p[0] + step[0] <= box.max[0] + 1e-4
    s2 = stage(workspace=box)
    back = run(s2, lambda t: frame(t, twist=Twist(t, np.array([-0.2, 0, 0, 0, 0, 0]))), 50)
    linear = KIN.jacobian(Q)[:3] @ back[-1].joint.values
    assert linear[0] < -0.1


def test_joint_at_its_position_limit_is_not_pushed_further() -> None:
    q = Q.copy()
    q[0] = KIN.upper[0]
    s = stage()
    out = run(s, lambda t: frame(t, q, joint=JointCommand(t, np.array([1.0, 0.3, 0, 0, 0, 0]))), 5)
    assert out[-1].joint.values[0] == 0.0 and out[-1].joint.values[1] > 0


@pytest.mark.parametrize("signal", ["twist", "joint", "gripper"])
def test_non_finite_command_is_a_stop_naming_its_producer(signal: str) -> None:
    s = stage({CommandMode.JOINT_VELOCITY, CommandMode.GRIPPER})
    t = 100.0
    value = {
        "twist": Twist(t, np.array([0, 0, np.inf, 0, 0, 0.0])),
        "joint": JointCommand(t, np.array([0, np.nan, 0, 0, 0, 0.0])),
        "gripper": GripperCommand(t, float("nan")),
    }[signal]
    command, event = s.step(frame(t, **{signal: value}), t, {signal: "bad-filter"})
    assert command.stop and np.all(command.joint.values == 0)
    assert event is not None and event.kind == "non-finite" and event.source == "bad-filter"
    # The event is reported once per stop, not every tick while it lasts.
    _, again = s.step(frame(t + PERIOD, **{signal: value}), t + PERIOD, {signal: "bad-filter"})
    assert again is None


def test_a_command_older_than_its_age_limit_is_dropped() -> None:
    s = stage()
    t = 100.0
    command, event = s.step(
        frame(t, joint=JointCommand(t - 0.2, np.full(6, 0.1))), t, {"joint": "map"}
    )
    assert command.stop and event is not None and event.kind == "stale-command"
    assert "0.200 s old" in event.message


def test_a_stale_interface_sample_is_a_stop() -> None:
    s = stage()
    t = 100.0
    f = frame(t, joint=JointCommand(t, np.full(6, 0.1)))
    f.sample = InterfaceSample(t - 1.0, 0, np.zeros(6))
    command, event = s.step(f, t, {})
    assert command.stop and event is not None and event.kind == "stale-sample"


def test_after_a_stop_motion_ramps_up_again_from_rest() -> None:
    s = stage()
    t = 100.0
    wanted = np.full(6, 0.5)
    run(s, lambda t: frame(t, joint=JointCommand(t, wanted)), 100, t0=t)
    s.step(frame(t + 1.0, joint=JointCommand(t + 0.5, wanted)), t + 1.0, {})  # stale: stop
    resumed, _ = s.step(frame(t + 1.01, joint=JointCommand(t + 1.01, wanted)), t + 1.01, {})
    assert not resumed.stop
    assert resumed.joint.values[0] == pytest.approx(LIMITS.joint_acceleration[0] * PERIOD)


def test_no_arm_state_is_a_stop() -> None:
    s = stage()
    f = frame(100.0, joint=JointCommand(100.0, np.zeros(6)))
    f.state = None
    command, event = s.step(f, 100.0, {})
    assert command.stop and event is not None and event.kind == "no-state"


# Timestamps: fresh means finite and 0 <= now - t <= the limit --------------------------


@pytest.mark.parametrize(
    ("stamp", "words"),
    [
        (float("nan"), "timestamp nan"),
        (100.5, "0.500 s in the future"),
        (1.7e9, "in the future"),  # time.time() where the monotonic clock is expected
    ],
    ids=["nan", "future", "wall-clock"],
)
def test_a_command_with_a_non_finite_or_future_timestamp_is_a_stop(
    stamp: float, words: str
) -> None:
    s = stage()
    t = 100.0
    for i in range(3):  # and it stays stopped: a future stamp never becomes fresh
        now = t + i * PERIOD
        command, event = s.step(frame(now, joint=JointCommand(stamp, np.full(6, 0.1))), now,
                                {"joint": "clock-bug"})  # fmt: skip
        assert command.stop and np.all(command.joint.values == 0)
        if i == 0:
            assert event is not None and event.kind == "bad-timestamp"
            assert event.source == "clock-bug" and words in event.message
        else:
            assert event is None


def test_an_arm_state_with_non_finite_joints_is_a_stop() -> None:
    s = stage()
    q = Q.copy()
    q[2] = np.nan
    command, event = s.step(frame(100.0, q, joint=JointCommand(100.0, np.zeros(6))), 100.0,
                            {"state": "arm"})  # fmt: skip
    assert command.stop and event is not None
    assert event.kind == "non-finite" and event.source == "arm"
    assert "joint positions" in event.message


def test_an_old_arm_state_is_a_stop() -> None:
    s = stage()
    t = 100.0
    f = frame(t, joint=JointCommand(t, np.full(6, 0.1)))
    f.state = ArmState(t - 10.0, Q, np.zeros(6))
    command, event = s.step(f, t, {"state": "arm"})
    assert command.stop and event is not None and event.kind == "stale-state"
    assert "10.000 s old" in event.message


@pytest.mark.parametrize(
    ("signal", "value", "words"),
    [
        ("twist", Twist(100.0, np.zeros(5)), "twist from map has shape (5,), not 6 values"),
        ("joint", JointCommand(100.0, np.zeros(7)), "joint velocity from map has shape (7,)"),
        ("joint", JointCommand(100.0, np.zeros((2, 3))), "has shape (2, 3)"),
        ("twist", Twist(100.0, "fast"), "twist from map is not numeric"),  # type: ignore[arg-type]
    ],
    ids=["short-twist", "long-joint", "matrix", "text"],
)
def test_a_command_of_the_wrong_shape_is_a_named_stop(signal: str, value: object,
                                                      words: str) -> None:  # fmt: skip
    command, event = stage().step(frame(100.0, **{signal: value}), 100.0, {signal: "map"})
    assert command.stop and event is not None and event.kind == "bad-shape"
    assert words in event.message


def test_an_arm_state_of_the_wrong_shape_is_a_named_stop() -> None:
    f = frame(100.0, joint=JointCommand(100.0, np.zeros(6)))
    f.state = ArmState(100.0, np.zeros(7), np.zeros(6))
    command, event = stage().step(f, 100.0, {"state": "arm"})
    assert command.stop and event is not None and event.kind == "bad-shape"


def test_an_unknown_joint_mode_is_a_stop() -> None:
    bad = JointCommand(100.0, np.zeros(6), mode="torque")  # type: ignore[arg-type]
    command, event = stage().step(frame(100.0, joint=bad), 100.0, {"joint": "map"})
    assert command.stop and event is not None and event.kind == "bad-command"


def test_a_sample_that_lost_tracking_is_a_stop() -> None:
    s = stage()
    f = frame(100.0, joint=JointCommand(100.0, np.full(6, 0.1)))
    lost = TrackedPose(100.0, Pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), valid=False)
    f.sample = InterfaceSample(100.0, 3, np.zeros(6), pose=lost)
    command, event = s.step(f, 100.0, {"sample": "vive"})
    assert command.stop and event is not None and event.kind == "tracking-lost"
    assert event.source == "vive"


def test_a_joint_position_command_from_rest_is_acceleration_limited() -> None:
    s = stage()
    target = Q + 0.5  # far: at the velocity limit it would jump a full velocity step
    out = run(s, lambda t: frame(t, joint=JointCommand(t, target, mode="position")), 3)
    accel = np.asarray(LIMITS.joint_acceleration)
    first = (out[0].joint.values - Q) / PERIOD
    assert out[0].joint.mode == "position"
    assert np.all(np.abs(first) <= accel * PERIOD + 1e-9)
    # The synthetic frames keep the arm at Q, so each step is the implied velocity.
    second = (out[1].joint.values - Q) / PERIOD
    assert np.all(np.abs(second - first) <= accel * PERIOD + 1e-9)
    assert np.abs(second).max() > np.abs(first).max()


def test_a_command_ramps_from_the_measured_velocity_after_activation() -> None:
    s = stage()
    moving = np.full(6, 0.4)  # the arm is still moving when the stage starts
    f = frame(100.0, joint=JointCommand(100.0, np.zeros(6)))
    f.state = ArmState(100.0, Q, moving)
    command, _ = s.step(f, 100.0, {})
    step = np.asarray(LIMITS.joint_acceleration).min() * PERIOD
    # Stopping from 0.4 rad/s takes ten ticks: the first command is one step down (all
    # joints together, so the direction is kept, at the slowest joint's acceleration).
    assert command.joint.values == pytest.approx(moving - step)


# Impedance --------------------------------------------------------------------------------

IMPEDANCE = DESCRIPTION.limits.impedance


def impedance_stage() -> SafetyStage:
    return stage({CommandMode.CARTESIAN_IMPEDANCE, CommandMode.JOINT_IMPEDANCE})


def test_an_absurd_cartesian_impedance_is_clamped_to_the_description() -> None:
    s = impedance_stage()
    tool = KIN.forward(Q)
    far = np.array([*tool.translation, 0.0, 0.0, 0.0])
    far[0] += 5.0
    wanted = ImpedanceCommand(0.0, far, np.full(6, 1e9), np.full(6, -1.0))
    out = run(s, lambda t: frame(t, impedance=ImpedanceCommand(
        t, wanted.setpoint, wanted.stiffness, wanted.damping)), 100)  # fmt: skip
    k_max = np.asarray(IMPEDANCE.cartesian_stiffness)
    d_min = np.asarray(IMPEDANCE.cartesian_damping)[:, 0]
    first, last = out[0].impedance, out[-1].impedance
    # Stiffness rises at the described rate from zero, never above its maximum.
    assert first.stiffness == pytest.approx(IMPEDANCE.stiffness_rate * k_max * PERIOD)
    assert last.stiffness == pytest.approx(k_max)
    assert np.all(last.damping == d_min)
    distance = np.linalg.norm(last.setpoint[:3] - tool.translation)
    assert distance == pytest.approx(IMPEDANCE.setpoint_distance)
    assert last.setpoint[0] > tool.translation[0]  # towards the wanted set-point
    angle = np.linalg.norm(pin.log3(tool.rotation.T @ pin.exp3(last.setpoint[3:])))
    assert angle == pytest.approx(IMPEDANCE.setpoint_angle)
    assert last.t == 100.0 + 99 * PERIOD  # re-stamped with the tick's time


def test_a_joint_impedance_set_point_stays_near_the_measured_joints() -> None:
    s = impedance_stage()
    wanted = Q + np.array([1.0, -1.0, 0.01, 0.0, 0.0, 0.0])
    out = run(s, lambda t: frame(t, impedance=ImpedanceCommand(
        t, wanted, np.full(6, 50.0), np.full(6, 100.0), space="joint")), 2)  # fmt: skip
    reach = IMPEDANCE.joint_setpoint_distance
    assert out[-1].impedance.setpoint == pytest.approx(
        Q + np.array([reach, -reach, 0.01, 0.0, 0.0, 0.0])
    )
    assert np.all(out[-1].impedance.damping == np.asarray(IMPEDANCE.joint_damping)[:, 1])


def test_a_non_finite_impedance_is_a_stop() -> None:
    s = impedance_stage()
    bad = ImpedanceCommand(100.0, np.zeros(6), np.full(6, np.nan), np.ones(6))
    command, event = s.step(frame(100.0, impedance=bad), 100.0, {"impedance": "fsm"})
    assert command.stop and command.impedance is None
    assert event is not None and event.kind == "non-finite" and event.source == "fsm"


def test_an_impedance_for_an_arm_described_without_limits_is_a_stop() -> None:
    ur = devices.load("ur5e")
    caps = ArmCapabilities("ur5e", 6, frozenset({CommandMode.CARTESIAN_IMPEDANCE}), 500.0)
    s = SafetyStage(caps, ur, KinematicModel.from_device(ur), SafetySection(), period=PERIOD,
                    ages=AGES)  # fmt: skip
    s.reset()
    command, event = s.step(frame(100.0, impedance=ImpedanceCommand(
        100.0, np.zeros(6), np.ones(6), np.ones(6))), 100.0, {"impedance": "fsm"})  # fmt: skip
    assert command.stop and command.impedance is None
    assert event is not None and event.kind == "bad-command" and "no limits" in event.message


def test_a_command_the_arm_stopped_following_is_not_a_reference() -> None:
    s = stage()
    wanted = np.asarray(LIMITS.joint_velocity)
    moving = run(s, lambda t: frame(t, joint=JointCommand(t, wanted)), 100)[-1]
    assert moving.joint.values == pytest.approx(wanted)
    # The arm is held back (a protective stop): it measures rest, the command says 0.5.
    t = 101.0
    command, _ = s.step(frame(t, joint=JointCommand(t, wanted)), t, {})
    accel = np.asarray(LIMITS.joint_acceleration)
    slack = accel * DESCRIPTION.limits.max_command_hold
    assert np.all(command.joint.values <= slack + accel * PERIOD + 1e-9)
    assert np.all(command.joint.values < wanted)
