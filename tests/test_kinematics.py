"""Kinematics of the generic arm checked against hand-computed poses and finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from assistio import devices
from assistio.errors import ConfigurationError
from assistio.kinematics import KinematicModel

# UR5-like link offsets of devices/generic-6dof/robot.urdf (every joint axis-aligned at q = 0).
D1, SHOULDER_Y, ELBOW_Y, A2, A3, D4Y, D5, D6 = (
    0.089159,
    0.13585,
    -0.1197,
    0.425,
    0.39225,
    0.093,
    0.09465,
    0.0823,
)
REACH_Y = SHOULDER_Y + ELBOW_Y + D4Y + D6
DT = 0.002
Q_GENERIC = np.array([0.3, -1.1, 1.4, -0.9, 1.2, 0.4])


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


TOOL_AT_ZERO = rot("x", -np.pi / 2)  # flange z points along +y when stretched out


@pytest.fixture(scope="module")
def km() -> KinematicModel:
    return KinematicModel.from_device("generic-6dof")


def test_model_attributes(km: KinematicModel) -> None:
    assert km.dof == 6
    assert km.joint_names[0] == "shoulder_pan_joint" and km.joint_names[-1] == "wrist_3_joint"
    assert km.lower[2] == pytest.approx(-np.pi) and km.upper[2] == pytest.approx(np.pi)
    np.testing.assert_allclose(km.velocity_limit, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    assert km.model.frames[km.tool_frame_id].name == "tool0"
    assert km.collision_model.ngeoms == 7  # one primitive per link, no meshes
    for obj in km.collision_model.geometryObjects:
        assert obj.meshPath == "" or not obj.meshPath.endswith((".stl", ".dae", ".obj"))


@pytest.mark.parametrize(
    ("q", "position", "rotation"),
    [
        (np.zeros(6), [A2 + A3, REACH_Y, D1 - D5], TOOL_AT_ZERO),
        (
            np.array([np.pi / 2, 0, 0, 0, 0, 0]),
            [-REACH_Y, A2 + A3, D1 - D5],
            rot("z", np.pi / 2) @ TOOL_AT_ZERO,
        ),
        (
            # shoulder lifted straight up: the whole arm turns -90° about y at the shoulder
            np.array([0, -np.pi / 2, 0, 0, 0, 0]),
            [D5, REACH_Y, D1 + A2 + A3],
            rot("y", -np.pi / 2) @ TOOL_AT_ZERO,
        ),
        (
            # wrist 2 turned 90°: the last link points along -x instead of +y
            np.array([0, 0, 0, 0, np.pi / 2, 0]),
            [A2 + A3 - D6, SHOULDER_Y + ELBOW_Y + D4Y, D1 - D5],
            rot("z", np.pi / 2) @ TOOL_AT_ZERO,
        ),
    ],
)
def test_forward_matches_hand_computation(
    km: KinematicModel, q: np.ndarray, position: list[float], rotation: np.ndarray
) -> None:
    pose = km.forward(q)
    np.testing.assert_allclose(pose.translation, position, atol=1e-12)
    np.testing.assert_allclose(pose.rotation, rotation, atol=1e-12)


def test_frame_pose_of_intermediate_link(km: KinematicModel) -> None:
    pose = km.frame_pose(np.zeros(6), "forearm_link")
    np.testing.assert_allclose(pose.translation, [A2, SHOULDER_Y + ELBOW_Y, D1], atol=1e-12)
    with pytest.raises(ConfigurationError, match="no frame 'nope'"):
        km.frame_pose(np.zeros(6), "nope")


@pytest.mark.parametrize("frame", [None, "wrist_2_link"])
def test_jacobian_matches_finite_differences(km: KinematicModel, frame: str | None) -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(-2.0, 2.0, 6)
    name = frame or "tool0"
    jac = km.jacobian(q, frame)
    assert jac.shape == (6, 6)
    h = 1e-6
    base = km.frame_pose(q, name)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        plus, minus = km.frame_pose(q + dq, name), km.frame_pose(q - dq, name)
        linear = (plus.translation - minus.translation) / (2 * h)
        angular = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)
        np.testing.assert_allclose(jac[:3, i], linear, atol=1e-7)
        np.testing.assert_allclose(jac[3:, i], angular, atol=1e-7)
    assert base.translation.shape == (3,)


def test_offset_base_frame_is_removed(km: KinematicModel, tmp_path: Path) -> None:
    """An arm mounted somewhere in its URDF world still reports poses in its own base frame."""
    text = km.urdf.read_text().replace(
        '<robot name="generic-6dof">',
        '<robot name="generic-6dof"><link name="world"/>'
        '<joint name="mount" type="fixed"><parent link="world"/><child link="base_link"/>'
        '<origin xyz="1 2 0.7" rpy="0.2 -0.1 0.5"/></joint>',
    )
    urdf = tmp_path / "mounted.urdf"
    urdf.write_text(text)
    mounted = KinematicModel(urdf, "tool0", "base_link")
    assert mounted.frame_pose(Q_GENERIC, "base_link").isIdentity(1e-12)
    assert mounted.forward(Q_GENERIC).isApprox(km.forward(Q_GENERIC), 1e-12)
    np.testing.assert_allclose(mounted.jacobian(Q_GENERIC), km.jacobian(Q_GENERIC), atol=1e-12)


def test_moving_base_frame_rejected(km: KinematicModel) -> None:
    with pytest.raises(ConfigurationError, match="must be fixed to the world"):
        KinematicModel(km.urdf, "tool0", "forearm_link")


def test_from_device_rejects_interfaces(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "puff"
    folder.mkdir()
    (folder / "device.toml").write_text('[device]\nname = "puff"\nkind = "interface"\n')
    monkeypatch.setenv(devices.ENV_VAR, str(tmp_path))
    devices.clear_cache()
    try:
        with pytest.raises(ConfigurationError, match="not an arm"):
            KinematicModel.from_device("puff")
    finally:
        devices.clear_cache()


def test_dls_tracks_twist_away_from_singularity(km: KinematicModel) -> None:
    twist = np.array([0.05, -0.03, 0.04, 0.2, -0.1, 0.15])
    dq = km.twist_to_joint_velocity(Q_GENERIC, twist, DT)
    np.testing.assert_allclose(km.jacobian(Q_GENERIC) @ dq, twist, atol=1e-9)
    # integrating the joint velocity for one tick moves the tool by twist * dt
    before, after = km.forward(Q_GENERIC), km.forward(Q_GENERIC + dq * DT)
    np.testing.assert_allclose(after.translation - before.translation, twist[:3] * DT, atol=1e-6)


def test_joint_at_limit_is_blocked_and_others_resolve(km: KinematicModel) -> None:
    q = Q_GENERIC.copy()
    q[3] = km.upper[3]
    jac = km.jacobian(q)
    twist = jac @ np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])  # wants wrist 1 past its limit
    dq = km.twist_to_joint_velocity(q, twist, DT)
    assert dq[3] == 0.0
    assert np.all(q + dq * DT <= km.upper + 1e-15)
    # the other five joints give the least-squares best of what is left, which beats stopping
    others = np.delete(jac, 3, axis=1)
    best = np.linalg.lstsq(others, twist, rcond=None)[0]
    residual = np.linalg.norm(jac @ dq - twist)
    assert residual == pytest.approx(np.linalg.norm(others @ best - twist), rel=1e-9)
    assert residual < 0.5 * np.linalg.norm(twist)
    # moving away from the limit is not restricted
    back = km.twist_to_joint_velocity(q, -twist, DT)
    np.testing.assert_allclose(jac @ back, -twist, atol=1e-9)


def test_joint_near_limit_stops_exactly_at_it(km: KinematicModel) -> None:
    q = Q_GENERIC.copy()
    q[2] = km.lower[2] + 1e-4
    twist = km.jacobian(q) @ np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    dq = km.twist_to_joint_velocity(q, twist, DT)
    assert q[2] + dq[2] * DT == pytest.approx(km.lower[2], abs=1e-12)


def test_velocity_limit_scales_uniformly(km: KinematicModel) -> None:
    desc = devices.load("generic-6dof")
    assert desc.limits is not None
    limit = np.array(desc.limits.joint_velocity)
    twist = np.array([1.5, -0.8, 1.0, 2.0, 1.0, -1.0])
    unlimited = km.twist_to_joint_velocity(Q_GENERIC, twist, DT, velocity_limit=np.full(6, 1e6))
    dq = km.twist_to_joint_velocity(Q_GENERIC, twist, DT, velocity_limit=limit)
    assert np.all(np.abs(dq) <= limit + 1e-12)
    assert np.max(np.abs(dq) / limit) == pytest.approx(1.0)
    cosine = dq @ unlimited / (np.linalg.norm(dq) * np.linalg.norm(unlimited))
    assert cosine == pytest.approx(1.0, abs=1e-12)
    # the tool still moves along the requested twist, only slower
    achieved = km.jacobian(Q_GENERIC) @ dq
    np.testing.assert_allclose(achieved / np.linalg.norm(achieved), twist / np.linalg.norm(twist))
    # the URDF limits apply by default
    default = km.twist_to_joint_velocity(Q_GENERIC, twist, DT)
    assert np.max(np.abs(default) / km.velocity_limit) == pytest.approx(1.0)


def test_near_singularity_speeds_stay_bounded(km: KinematicModel) -> None:
    q = np.array([0.0, -0.5, 1e-4, 0.0, 1e-4, 0.0])  # elbow stretched, wrist axes aligned
    jac = km.jacobian(q)
    u, s, _ = np.linalg.svd(jac)
    assert s[-1] < 1e-3
    u_weak = u[:, -1]
    twist = 0.1 * u_weak  # ask for motion the arm can barely make
    undamped = np.linalg.pinv(jac) @ twist
    dq = km.twist_to_joint_velocity(q, twist, DT, velocity_limit=np.full(6, 1e6))
    assert np.linalg.norm(undamped) > 100.0
    assert np.all(np.isfinite(dq))
    assert np.linalg.norm(dq) < 3.0
    # exactly singular (q = 0) gives no motion along the lost direction and finite speeds
    dq0 = km.twist_to_joint_velocity(np.zeros(6), np.array([0.1, 0, 0, 0, 0, 0]), DT)
    assert np.all(np.isfinite(dq0)) and np.linalg.norm(dq0) < 3.0


def test_rejects_bad_inputs(km: KinematicModel) -> None:
    with pytest.raises(ValueError, match="dt"):
        km.twist_to_joint_velocity(Q_GENERIC, np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="finite"):
        km.twist_to_joint_velocity(Q_GENERIC, np.array([np.nan, 0, 0, 0, 0, 0]), DT)
    with pytest.raises(ValueError, match="shape"):
        km.twist_to_joint_velocity(Q_GENERIC, np.zeros(3), DT)


def test_clamp_position(km: KinematicModel) -> None:
    q = np.array([7.0, -7.0, 4.0, 0.1, -0.2, 0.3])
    np.testing.assert_allclose(km.clamp_position(q), [2 * np.pi, -2 * np.pi, np.pi, 0.1, -0.2, 0.3])
