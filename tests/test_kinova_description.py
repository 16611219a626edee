"""devices/kinova-j2s7s300 against Kinova's DH table and the 6-DoF Jaco of example-robot-data.

The FK reference is a plain numpy DH chain, so the test checks the URDF's frames and
offsets, not pinocchio against itself. The cross-check builds example-robot-data's
j2s6s200 (Kinova's own description, shipped as data) and compares the joints the two
arms share: base, shoulder, the 0.41 m upper arm, elbow and forearm.
"""

from __future__ import annotations

import importlib.metadata
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from assistio import devices
from assistio.errors import ConfigurationError
from assistio.kinematics import KinematicModel

NAME = "kinova-j2s7s300"
ARM = [f"j2s7s300_joint_{i}" for i in range(1, 8)]
FINGERS = [f"j2s7s300_joint_finger_{i}" for i in range(1, 4)]

# Kinova's published lengths for the 7-DoF spherical-wrist Jaco Gen2 (metres).
D1, D2, D3, D4, D5, D6, D7, E2 = 0.2755, 0.2050, 0.2050, 0.2073, 0.10375, 0.10375, 0.1600, 0.0098
# Kinova's classic DH table; theta_i = SIGN_i * q_i + OFFSET_i with q the SDK's angles.
ALPHA = (math.pi / 2,) * 6 + (math.pi,)
D = (-D1, 0.0, -(D2 + D3), -E2, -(D4 + D5), 0.0, -(D6 + D7))
SIGN = (1, -1, 1, 1, 1, 1, 1)
OFFSET = (0.0, 0.0, math.pi, 0.0, 0.0, 0.0, -math.pi / 2)
BASE_TO_FRAME0 = np.diag([1.0, -1.0, -1.0, 1.0])  # Rx(pi): DH frame 0 has z down
DEG = math.pi / 180

CONFIGS = [
    [0.0, math.pi, math.pi, math.pi, math.pi, math.pi, math.pi],
    [4.8, 2.9, 0.0, 0.75, 4.6, 4.5, 5.0],
    [0.3, 1.2, -1.9, 2.1, -1.4, 3.7, 0.7],
    [-2.5, 4.0, 2.2, 5.3, 2.9, 1.5, -5.0],
    [6.0, 0.9, 3.0, 0.6, -0.2, 5.0, 6.2],
]


def dh_forward(q: list[float]) -> np.ndarray:
    """Standard DH: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), with a = 0 on every joint."""
    pose = BASE_TO_FRAME0.copy()
    for qi, s, off, d, alpha in zip(q, SIGN, OFFSET, D, ALPHA, strict=True):
        theta = s * qi + off
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        pose = pose @ np.array(
            [
                [ct, -st * ca, st * sa, 0.0],
                [st, ct * ca, -ct * sa, 0.0],
                [0.0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
    return pose


@pytest.fixture(scope="module")
def desc() -> devices.DeviceDescription:
    return devices.load(NAME)


@pytest.fixture(scope="module")
def model() -> KinematicModel:
    return KinematicModel.from_device(NAME)


def urdf_root(desc: devices.DeviceDescription) -> ET.Element:
    assert desc.urdf is not None
    return ET.parse(desc.urdf).getroot()


def test_description_loads(desc: devices.DeviceDescription) -> None:
    assert (desc.kind, desc.vendor) == ("arm", "Kinova")
    assert desc.rates["command_hz"] == 100
    assert desc.kinematics is not None and desc.urdf is not None and desc.urdf.is_file()
    assert (desc.kinematics.base_frame, desc.kinematics.tool_frame) == (
        "base_link",
        "j2s7s300_end_effector",
    )
    assert desc.kinematics.joints == ARM


def test_model_has_the_seven_arm_joints_and_locks_the_fingers(model: KinematicModel) -> None:
    full = pin.buildModelFromUrdf(str(model.urdf))
    assert list(full.names)[1:] == ARM + FINGERS
    assert model.dof == 7
    assert model.joint_names == ARM
    assert model.jacobian(np.array(CONFIGS[1])).shape == (6, 7)
    dq = model.twist_to_joint_velocity(np.array(CONFIGS[1]), np.array([0.05, 0, 0, 0, 0, 0]), 0.01)
    assert dq.shape == (7,)
    np.testing.assert_allclose(
        model.jacobian(np.array(CONFIGS[1])) @ dq, [0.05, 0, 0, 0, 0, 0], atol=1e-9
    )


@pytest.mark.parametrize("q", CONFIGS)
def test_forward_kinematics_matches_the_dh_chain(model: KinematicModel, q: list[float]) -> None:
    pose = model.forward(np.array(q))
    reference = dh_forward(q)
    np.testing.assert_allclose(pose.translation, reference[:3, 3], atol=1e-6)
    np.testing.assert_allclose(pose.rotation, reference[:3, :3], atol=1e-6)


def test_candle_pose_is_the_arm_straight_up(model: KinematicModel) -> None:
    pose = model.forward(np.array(CONFIGS[0]))
    height = D1 + D2 + D3 + D4 + D5 + D6 + D7
    np.testing.assert_allclose(pose.translation, [0.0, E2, height], atol=1e-9)
    np.testing.assert_allclose(pose.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-9)  # tool z up


def test_limits(model: KinematicModel, desc: devices.DeviceDescription) -> None:
    two_pi = 2 * math.pi
    lower = [-two_pi, 47 * DEG, -two_pi, 30 * DEG, -two_pi, 65 * DEG, -two_pi]
    upper = [two_pi, 313 * DEG, two_pi, 330 * DEG, two_pi, 295 * DEG, two_pi]
    np.testing.assert_allclose(model.lower, lower)
    np.testing.assert_allclose(model.upper, upper)
    speeds = [36 * DEG] * 4 + [48 * DEG] * 3
    np.testing.assert_allclose(model.velocity_limit, speeds)
    assert desc.limits is not None
    np.testing.assert_allclose(desc.limits.joint_velocity, speeds)
    assert len(desc.limits.joint_acceleration) == 7
    assert all(0.5 < a < 10.0 for a in desc.limits.joint_acceleration)
    assert desc.limits.cartesian_linear_velocity == 0.2
    assert desc.limits.cartesian_angular_velocity == 0.6
    fingers = [j for j in urdf_root(desc).iter("joint") if j.get("name") in FINGERS]
    assert len(fingers) == 3
    for joint in fingers:
        limit = joint.find("limit")
        assert joint.get("type") == "revolute" and limit is not None
        assert (float(limit.get("lower")), float(limit.get("upper"))) == (0.0, 1.51)


def test_every_link_has_primitive_collision_geometry_and_an_inertial(
    desc: devices.DeviceDescription, model: KinematicModel
) -> None:
    root = urdf_root(desc)
    links = {link.get("name"): link for link in root.iter("link")}
    virtual = {"j2s7s300_end_effector"}
    assert len(links) == 1 + 7 + 3 + len(virtual)
    shapes_total = 0
    for name, link in links.items():
        shapes = [shape.tag for g in link.findall("collision/geometry") for shape in g]
        if name in virtual:
            assert not shapes and link.find("inertial") is None
            continue
        assert shapes and set(shapes) <= {"cylinder", "sphere", "box"}, name
        mass = link.find("inertial/mass")
        assert mass is not None and float(mass.get("value")) > 0.0, name
        shapes_total += len(shapes)
    # Locking the fingers keeps their geometry (open) in the collision model.
    assert len(model.collision_model.geometryObjects) == shapes_total


# -- cross-check against Kinova's 6-DoF j2s6s200 in example-robot-data --------------------


@pytest.fixture(scope="module")
def jaco6() -> tuple[pin.Model, Path]:
    """example-robot-data's `kinova` robot (j2s6s200), built straight from its URDF.

    The package ships only data since 4.4 (the `load` helpers moved to
    example-robot-data-loaders), so the URDF is found through the distribution's files.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install example-robot-data)")
    files = [
        f
        for f in dist.files or []
        if f.as_posix().endswith("kinova_description/robots/kinova.urdf")
    ]
    if not files:
        pytest.skip("this example-robot-data has no kinova_description")
    path = Path(str(dist.locate_file(files[0])))
    return pin.buildModelFromUrdf(str(path)), path


def _q6(model6: pin.Model, angles: dict[int, float]) -> np.ndarray:
    """A j2s6s200 configuration: its continuous joints take (cos, sin) in pinocchio."""
    q = pin.neutral(model6)
    for jid, angle in angles.items():
        joint = model6.joints[jid]
        if joint.nq == 2:
            q[joint.idx_q : joint.idx_q + 2] = math.cos(angle), math.sin(angle)
        else:
            q[joint.idx_q] = angle
    return q


def _placements(model: pin.Model, q: np.ndarray, base: str) -> tuple[list[pin.SE3], np.ndarray]:
    """Joint placements and rotation axes (one row per joint, signed), in the frame ``base``.

    Index 0 is the universe. The axis comes from the Jacobian, so a joint declared with
    axis -z turns the same way as one declared +z in a frame flipped about x.
    """
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    inv = pin.updateFramePlacement(model, data, model.getFrameId(base)).inverse()
    axes = np.zeros((model.njoints, 3))
    for jid in range(1, model.njoints):
        axes[jid] = inv.rotation @ data.J[3:, model.joints[jid].idx_v]
    return [inv * m for m in data.oMi], axes


def test_shared_dimensions_match_the_6dof_jaco(model: KinematicModel, jaco6) -> None:
    model6, _ = jaco6
    assert list(model6.names)[1:] == [f"j2s6s200_joint_{i}" for i in range(1, 7)]
    six, axes6 = _placements(model6, pin.neutral(model6), "j2s6s200_link_base")
    seven, axes7 = _placements(model.model, np.array(CONFIGS[1]), "base_link")
    # D1: the shoulder (joint 2) above the base plane, along the joint-1 axis. 1e-9 m.
    assert six[2].translation[2] == pytest.approx(D1, abs=1e-9)
    assert seven[2].translation[2] == pytest.approx(D1, abs=1e-9)
    # The upper arm, D2 + D3 = 0.41 m from the shoulder to the elbow (joint 3 of the 6-DoF,
    # joint 4 of the 7-DoF). 1e-9 m.
    upper6 = np.linalg.norm(six[3].translation - six[2].translation)
    upper7 = np.linalg.norm(seven[4].translation - seven[2].translation)
    assert upper6 == pytest.approx(D2 + D3, abs=1e-9)
    assert upper7 == pytest.approx(D2 + D3, abs=1e-9)
    # Joint 1: the same vertical axis (pointing down: positive turns clockwise seen from
    # above) through the base origin on both. 1e-9.
    for placements, axes in ((six, axes6), (seven, axes7)):
        np.testing.assert_allclose(axes[1], [0, 0, -1], atol=1e-9)
        np.testing.assert_allclose(placements[1].translation[:2], [0, 0], atol=1e-9)


def test_shared_joints_move_like_the_6dof_jaco(model: KinematicModel, jaco6) -> None:
    """With joint 3 at 0 the 7-DoF's joints 1, 2, 4 are the 6-DoF's joints 1, 2, 3 (same angles).

    Axes of joints 1, 2, elbow and forearm and the forearm's end agree to 1e-9; the elbow
    point to 2 mm, because the 6-DoF places a 1.6 mm offset at the shoulder that Kinova's
    DH table folds into e2 at the elbow (the two meet again at the forearm).
    """
    model6, _ = jaco6
    rng = np.random.default_rng(7)
    for _ in range(10):
        q1, q2, elbow = rng.uniform(-math.pi, math.pi), rng.uniform(0.9, 5.4), rng.uniform(0.6, 5.6)
        q6 = _q6(model6, {1: q1, 2: q2, 3: elbow})
        six, axes6 = _placements(model6, q6, "j2s6s200_link_base")
        q7 = np.array([q1, q2, 0.0, elbow, 1.0, 3.0, -2.0])
        seven, axes7 = _placements(model.model, q7, "base_link")
        for j6, j7 in ((1, 1), (2, 2), (3, 4), (4, 5)):
            np.testing.assert_allclose(axes6[j6], axes7[j7], atol=1e-9)
        np.testing.assert_allclose(six[3].translation, seven[4].translation, atol=2e-3)
        forearm_end = seven[5].act(np.array([0.0, 0.0, -D4]))  # D4 along the forearm
        np.testing.assert_allclose(six[4].translation, forearm_end, atol=1e-9)


def test_shared_joint_limits_match_the_6dof_jaco(model: KinematicModel, jaco6) -> None:
    _, path = jaco6
    limits6 = {
        j.get("name"): (j.get("type"), j.find("limit"))
        for j in ET.parse(path).getroot().findall("joint")
    }
    kind, limit = limits6["j2s6s200_joint_1"]
    assert kind == "continuous" and limit is not None  # unlimited; the URDF bound is +-2 pi
    assert float(limit.get("lower")) == pytest.approx(model.lower[0], abs=1e-9)
    assert float(limit.get("upper")) == pytest.approx(model.upper[0], abs=1e-9)
    # Shoulder: the same 47..313 deg; speeds 36 deg/s (joints 1, 2, elbow), 48 deg/s (forearm).
    kind, limit = limits6["j2s6s200_joint_2"]
    assert kind == "revolute" and limit is not None
    assert float(limit.get("lower")) == pytest.approx(model.lower[1], abs=1e-9)
    assert float(limit.get("upper")) == pytest.approx(model.upper[1], abs=1e-9)
    for j6, j7 in ((1, 0), (2, 1), (3, 3), (4, 4)):
        _, limit = limits6[f"j2s6s200_joint_{j6}"]
        assert float(limit.get("velocity")) == pytest.approx(model.velocity_limit[j7], abs=1e-9)


# -- SDK facts for the driver and the emulator ----------------------------------------------


def test_protocol_constants(desc: devices.DeviceDescription) -> None:
    p = desc.protocol
    assert p["library"] == "Kinova.API.USBCommandLayerUbuntu.so"
    types = ("position_cartesian", "position_angular", "velocity_cartesian", "velocity_angular")
    assert [p[t] for t in types] + [p["time_delay"]] == [1, 2, 7, 8, 12]
    assert p["command_period"] == pytest.approx(1.0 / desc.rates["command_hz"])
    assert p["trajectory_buffer"] == 2000
    assert p["angular_unit"] == "deg" and p["actuator_count"] == 7
    assert p["finger_count"] == len(p["finger_joints"]) == 3
    assert p["finger_joints"] == FINGERS
    assert p["finger_range"] == [0.0, 6800.0]
    assert p["NO_ERROR_KINOVA"] == 1
    codes = {k: v for k, v in p.items() if k.startswith(("ERROR_", "JACO_"))}
    assert len(set(codes.values())) == len(codes) and 1 not in codes.values()
    assert p["ERROR_API_NOT_INITIALIZED"] == 2101


# -- the [kinematics] joints selection -------------------------------------------------------


def test_joint_selection_errors(model: KinematicModel) -> None:
    with pytest.raises(ConfigurationError, match="no joint 'wrist'"):
        KinematicModel(model.urdf, "j2s7s300_end_effector", joints=[*ARM[:6], "wrist"])
    with pytest.raises(ConfigurationError, match="URDF order"):
        KinematicModel(model.urdf, "j2s7s300_end_effector", joints=[ARM[1], ARM[0], *ARM[2:]])
    full = KinematicModel(model.urdf, "j2s7s300_end_effector")
    assert full.dof == 10


def test_joint_selection_must_match_the_limits(tmp_path: Path, monkeypatch, desc) -> None:
    folder = tmp_path / NAME
    folder.mkdir()
    assert desc.urdf is not None
    (folder / "robot.urdf").write_text(desc.urdf.read_text())
    text = (desc.path / devices.DESCRIPTION_FILE).read_text()
    (folder / devices.DESCRIPTION_FILE).write_text(text.replace('"j2s7s300_joint_7",\n', ""))
    monkeypatch.setenv(devices.ENV_VAR, str(tmp_path))
    devices.clear_cache()
    try:
        with pytest.raises(ConfigurationError, match="joints has 6 names but joint_velocity 7"):
            devices.load(NAME)
    finally:
        devices.clear_cache()
