"""The safety stage on its own: limits, workspace, non-finite and stale commands."""

from __future__ import annotations

import numpy as np
import pytest

from assistio import devices
from assistio.arm import ArmCapabilities, CommandMode
from assistio.config import SafetySection, Workspace
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import ArmState, GripperCommand, InterfaceSample, JointCommand, Twist
from assistio.safety import SafetyStage

PERIOD = 0.01
Q = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
DESCRIPTION = devices.load("generic-6dof")
LIMITS = DESCRIPTION.limits
KIN = KinematicModel.from_device(DESCRIPTION)


def stage(modes: set[CommandMode] | None = None, **safety: object) -> SafetyStage:
    caps = ArmCapabilities(
        "generic-6dof", 6, frozenset(modes or {CommandMode.JOINT_VELOCITY}), 500.0
    )
    s = SafetyStage(
        caps, DESCRIPTION, KIN, SafetySection(**safety), period=PERIOD, max_command_age=0.05
    )
    s.reset()
    return s


def frame(t: float, q: np.ndarray = Q, **signals: object) -> Frame:
    f = Frame(t, 0, InterfaceSample(t, 0, np.zeros(6)), ArmState(t, q, np.zeros(6)))
    for name, value in signals.items():
        setattr(f, name, value)
    return f


def run(s: SafetyStage, make: object, ticks: int, t0: float = 100.0) -> list:
    out = []
    for i in range(ticks):
        t = t0 + i * PERIOD
        command, _ = s.step(make(t), t, {})  # type: ignore[operator]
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
