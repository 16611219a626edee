"""Device descriptions load, validate and report errors the user can act on."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from assistio import devices
from assistio.errors import ConfigurationError

ARM_TOML = """\
[device]
name = "{name}"
kind = "arm"
[kinematics]
urdf = "robot.urdf"
base_frame = "base_link"
tool_frame = "tool0"
[limits]
joint_velocity = [1.0, 1.0]
joint_acceleration = [2.0, 2.0]
cartesian_linear_velocity = 0.25
cartesian_angular_velocity = 1.0
cartesian_linear_acceleration = 1.0
cartesian_angular_acceleration = 4.0
"""

INTERFACE_TOML = """\
[device]
name = "{name}"
kind = "interface"
vendor = "acme"
[rates]
report_hz = 100
[thresholds]
soft_sip = -0.2
"""


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    monkeypatch.setenv(devices.ENV_VAR, str(tmp_path))
    devices.clear_cache()
    yield tmp_path
    devices.clear_cache()


def write(root: Path, name: str, text: str, urdf: bool = True) -> Path:
    folder = root / name
    folder.mkdir()
    (folder / "device.toml").write_text(text.format(name=name))
    if urdf:
        (folder / "robot.urdf").write_text("<robot name='x'/>")
    return folder


def test_generic_arm_loads() -> None:
    desc = devices.load("generic-6dof")
    assert desc.name == "generic-6dof"
    assert desc.kind == "arm"
    assert desc.vendor == "assistio"
    assert desc.model == "Generic 6-DoF arm"
    assert desc.urdf is not None and desc.urdf.is_absolute() and desc.urdf.is_file()
    assert desc.urdf.parent == desc.path
    assert desc.kinematics is not None
    assert (desc.kinematics.base_frame, desc.kinematics.tool_frame) == ("base_link", "tool0")
    assert desc.limits is not None
    assert len(desc.limits.joint_velocity) == len(desc.limits.joint_acceleration) == 6
    assert desc.limits.cartesian_linear_velocity == 0.25
    assert desc.rates["control_hz"] == 500
    assert dict(desc.protocol) == {}
    assert "generic-6dof" in devices.available()


def test_names_are_normalised_and_cached() -> None:
    assert devices.load("Generic_6DOF") is devices.load("generic-6dof")


def test_unknown_device_lists_available(root: Path) -> None:
    write(root, "puff-box", INTERFACE_TOML, urdf=False)
    with pytest.raises(ConfigurationError) as err:
        devices.load("no-such-arm")
    assert "no-such-arm" in str(err.value)
    assert "generic-6dof" in str(err.value)
    assert "puff-box" in str(err.value)


def test_env_path_comes_first(root: Path) -> None:
    write(root, "generic-6dof", ARM_TOML)
    desc = devices.load("generic-6dof")
    assert desc.path == (root / "generic-6dof").resolve()
    assert desc.limits is not None and len(desc.limits.joint_velocity) == 2


def test_interface_has_no_kinematics(root: Path) -> None:
    write(root, "puff-box", INTERFACE_TOML, urdf=False)
    desc = devices.load("puff_box")
    assert (desc.kind, desc.vendor, desc.urdf, desc.limits) == ("interface", "acme", None, None)
    assert desc.rates == {"report_hz": 100.0}
    assert desc.thresholds == {"soft_sip": -0.2}


def test_syntax_error_reports_line_and_column(root: Path) -> None:
    write(root, "bad", '[device]\nname = "bad"\nkind = = "arm"\n')
    with pytest.raises(ConfigurationError, match=r"device\.toml: invalid TOML") as err:
        devices.load("bad")
    assert "line 3" in str(err.value) and "column" in str(err.value)
    assert str(root / "bad") in str(err.value)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("joint_velocity = [1.0, 1.0]", 'joint_velocity = "fast"', "[limits] joint_velocity:"),
        ("joint_velocity = [1.0, 1.0]", "joint_velocity = [1.0, -1.0]", "joint_velocity[1]:"),
        (
            'tool_frame = "tool0"',
            'tool_frame = "tool0"\nflange = 1',
            "[kinematics] flange: unknown key",
        ),
        ('kind = "arm"', 'kind = "robot"', "[device] kind:"),
        (
            "joint_acceleration = [2.0, 2.0]",
            "joint_acceleration = [2.0]",
            "[limits]: joint_velocity has 2",
        ),
        ("[limits]", "[extras]\n[limits]", "[extras]: unknown table"),
    ],
)
def test_bad_values_name_table_and_key(root: Path, old: str, new: str, expected: str) -> None:
    write(root, "arm", ARM_TOML.replace(old, new))
    with pytest.raises(ConfigurationError) as err:
        devices.load("arm")
    message = str(err.value)
    assert message.startswith(str(root / "arm" / "device.toml") + ": ")
    assert expected in message


def test_arm_needs_kinematics(root: Path) -> None:
    text = ARM_TOML.split("[kinematics]")[0] + "[limits]" + ARM_TOML.split("[limits]")[1]
    write(root, "arm", text)
    with pytest.raises(ConfigurationError, match=r"\[kinematics\] is required"):
        devices.load("arm")


def test_interface_rejects_limits(root: Path) -> None:
    write(root, "box", INTERFACE_TOML + "[limits]\njoint_velocity = [1.0]\n", urdf=False)
    with pytest.raises(ConfigurationError, match=r"\[limits\]"):
        devices.load("box")


def test_missing_urdf_and_name_mismatch(root: Path) -> None:
    write(root, "arm", ARM_TOML, urdf=False)
    with pytest.raises(ConfigurationError, match=r"\[kinematics\] urdf: .*does not exist"):
        devices.load("arm")
    write(root, "other", INTERFACE_TOML.replace("{name}", "someone-else"), urdf=False)
    with pytest.raises(ConfigurationError, match=r"\[device\] name: 'someone-else'"):
        devices.load("other")
