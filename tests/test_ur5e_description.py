"""devices/ur5e against Universal Robots' published DH parameters, computed independently.

The FK reference here is a plain numpy DH chain, so the test checks the URDF's frames
and offsets, not pinocchio against itself.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from assistio import devices
from assistio.kinematics import KinematicModel

# UR5e (e-Series), metres and radians: d, a, alpha per joint.
D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

CONFIGS = [
    [0.0] * 6,
    [0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0],
    [0.3, -1.2, 1.9, -2.1, -1.4, 0.7],
    [-2.5, -0.4, -2.2, 1.3, 2.9, -5.0],
    [6.0, -6.0, 3.0, 5.5, -0.2, 6.2],
]


def dh_forward(q: list[float]) -> np.ndarray:
    """Standard DH: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    pose = np.eye(4)
    for theta, d, a, alpha in zip(q, D, A, ALPHA, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        pose = pose @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return pose


@pytest.fixture(scope="module")
def model() -> KinematicModel:
    return KinematicModel.from_device("ur5e")


@pytest.mark.parametrize("q", CONFIGS)
def test_forward_kinematics_matches_the_dh_chain(model: KinematicModel, q: list[float]) -> None:
    pose = model.forward(np.array(q))
    reference = dh_forward(q)
    np.testing.assert_allclose(pose.translation, reference[:3, 3], atol=1e-6)
    np.testing.assert_allclose(pose.rotation, reference[:3, :3], atol=1e-6)


def test_zero_pose_is_the_stretched_arm(model: KinematicModel) -> None:
    # x = a2 + a3, y = -(d4 + d6), z = d1 - d5: the arm along -x, flange pointing -y.
    pose = model.forward(np.zeros(6))
    np.testing.assert_allclose(pose.translation, [-0.8172, -0.2329, 0.0628], atol=1e-9)


def test_limits(model: KinematicModel) -> None:
    two_pi = 2 * math.pi
    np.testing.assert_allclose(model.upper, [two_pi, two_pi, math.pi, two_pi, two_pi, two_pi])
    np.testing.assert_allclose(model.lower, -model.upper)
    np.testing.assert_allclose(model.velocity_limit, [math.pi] * 6)  # 180 deg/s
    desc = devices.load("ur5e")
    assert desc.limits is not None
    np.testing.assert_allclose(desc.limits.joint_velocity, model.velocity_limit)
    assert len(desc.limits.joint_acceleration) == 6
    assert desc.limits.cartesian_linear_velocity == 1.0
    assert desc.kinematics is not None
    assert (desc.kinematics.base_frame, desc.kinematics.tool_frame) == ("base_link", "tool0")


def test_every_moving_link_has_cylinder_collision_geometry() -> None:
    desc = devices.load("ur5e")
    assert desc.urdf is not None
    root = ET.parse(desc.urdf).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    assert set(links) == {
        "base_link",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
        "tool0",
    }
    for name, link in links.items():
        shapes = [shape.tag for g in link.findall("collision/geometry") for shape in g]
        if name == "tool0":
            assert not shapes
        else:
            assert shapes and set(shapes) == {"cylinder"}, name


def test_protocol_constants() -> None:
    p = devices.load("ur5e").protocol
    assert (p["rtde_port"], p["dashboard_port"], p["script_port"]) == (30004, 29999, 30003)
    assert p["stream_hz"] == 500
    doubles = [*p["value_registers"], p["acceleration_register"], p["servo_time_register"]]
    ints_in = [p["mode_register"], p["watchdog_register"]]
    ints_out = [p["state_register"], p["watchdog_echo_register"]]
    for bank in (doubles, ints_in, ints_out):
        assert len(set(bank)) == len(bank)
        assert all(24 <= r <= 47 for r in bank)
    modes = [p[f"mode_{m}"] for m in ("idle", "speedj", "speedl", "servoj", "stop")]
    assert len(set(modes)) == 5
    assert 0.0 < p["watchdog_timeout"] <= 0.1
