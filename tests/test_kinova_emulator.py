"""The Jaco emulator through its SDK library, driven by a tiny ctypes client written here.

The client declares the SDK's structures itself from PROTOCOLS.md and the SDK
documentation (not the driver's, not the emulator's), loads the emulated library with
ctypes.CDLL like any SDK user, and checks what the controller does by values read back
through the SDK and seen in the world.

Every test runs on a simulated clock (the emulator's threads and the test's own waits),
so rates, distances and stop times are exact, whatever the load of the machine.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pinocchio.utils import rotate

from assistio import clock, devices, registry
from assistio.clock import SimulatedClock
from assistio.errors import ConfigurationError
from assistio.kinematics import KinematicModel
from assistio.sim import SimContext
from assistio_sims.kinova import KinovaEmulator, KinovaEmulatorConfig, library
from assistio_sims.world import WorldSim, WorldSimConfig

PROTOCOL = devices.load("kinova-j2s7s300").protocol
OK = PROTOCOL["NO_ERROR_KINOVA"]
VELOCITY = PROTOCOL["velocity_angular"]
#: A pose clear of singularities and joint limits (degrees).
HOME = [0.0, 200.0, 180.0, 240.0, 180.0, 120.0, 0.0]
F = ctypes.c_float


# A tiny SDK client ---------------------------------------------------------------------------


def _floats(*names: str) -> list[tuple[str, Any]]:
    return [(n, F) for n in names]


class Cartesian(ctypes.Structure):
    _fields_ = _floats("X", "Y", "Z", "ThetaX", "ThetaY", "ThetaZ")


class Angular(ctypes.Structure):
    _fields_ = _floats(*(f"Actuator{i}" for i in range(1, 8)))


class Fingers(ctypes.Structure):
    _fields_ = _floats("Finger1", "Finger2", "Finger3")


class AngularPosition(ctypes.Structure):
    _fields_ = [("Actuators", Angular), ("Fingers", Fingers)]


class CartesianPosition(ctypes.Structure):
    _fields_ = [("Coordinates", Cartesian), ("Fingers", Fingers)]


class UserPosition(ctypes.Structure):
    _fields_ = [
        ("Type", ctypes.c_int),
        ("Delay", F),
        ("CartesianPosition", Cartesian),
        ("Actuators", Angular),
        ("HandMode", ctypes.c_int),
        ("Fingers", Fingers),
    ]


class TrajectoryPoint(ctypes.Structure):
    _fields_ = [
        ("Position", UserPosition),
        ("LimitationsActive", ctypes.c_int),
        ("SynchroType", ctypes.c_int),
        ("Limitations", F * 9),
    ]


class FIFO(ctypes.Structure):
    _fields_ = [
        ("TrajectoryCount", ctypes.c_uint),
        ("UsedPercentage", F),
        ("MaxSize", ctypes.c_uint),
    ]


class Device(ctypes.Structure):
    _fields_ = [("SerialNumber", ctypes.c_char * 20), ("Model", ctypes.c_char * 20)] + [
        (n, ctypes.c_int)
        for n in ("VersionMajor", "VersionMinor", "VersionRelease", "DeviceType", "DeviceID")
    ]


class Client:
    """An SDK user: loads the library by path and calls it like Kinova's own."""

    def __init__(self, path: Path) -> None:
        self.lib = ctypes.CDLL(str(path))
        for name in ("SendBasicTrajectory", "SendAdvanceTrajectory"):
            getattr(self.lib, name).argtypes = [TrajectoryPoint]
        self.lib.SetActiveDevice.argtypes = [Device]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.lib, name)

    def start(self) -> None:
        assert self.lib.InitAPI() == OK
        assert self.lib.StartControlAPI() == OK

    def angular(self, function: str = "GetAngularPosition") -> tuple[list[float], list[float]]:
        out = AngularPosition()
        assert getattr(self.lib, function)(ctypes.byref(out)) == OK
        return (
            [getattr(out.Actuators, f"Actuator{i}") for i in range(1, 8)],
            [getattr(out.Fingers, f"Finger{i}") for i in range(1, 4)],
        )

    def send(
        self,
        kind: int,
        actuators: list[float] | None = None,
        cartesian: list[float] | None = None,
        hand: int = 0,
        fingers: list[float] | None = None,
    ) -> int:
        point = TrajectoryPoint()
        pos = point.Position
        pos.Type = kind
        for i, v in enumerate(actuators or []):
            setattr(pos.Actuators, f"Actuator{i + 1}", v)
        for (name, _), v in zip(Cartesian._fields_, cartesian or [], strict=False):
            setattr(pos.CartesianPosition, name, v)
        pos.HandMode = hand
        for i, v in enumerate(fingers or []):
            setattr(pos.Fingers, f"Finger{i + 1}", v)
        return int(self.lib.SendBasicTrajectory(point))

    def fifo(self) -> FIFO:
        out = FIFO()
        assert self.lib.GetGlobalTrajectoryInfo(ctypes.byref(out)) == OK
        return out


def stream(client: Client, seconds: float, **point: Any) -> float:
    """Send one point every 10 ms for `seconds`; returns when the last one went out."""
    due = clock.now()
    end = due + seconds
    sent = due
    while due < end:
        assert client.send(**point) == OK
        sent = clock.now()
        due += 0.01
        clock.sleep_until(due)
    return sent


def wait_for(condition: Any, timeout: float = 2.0) -> float:
    """Poll every millisecond; the (simulated) time at which `condition` held."""
    start = clock.now()
    while not condition():
        assert clock.now() - start < timeout, "condition not met in time"
        clock.sleep(0.001)
    return clock.now()


# Fixtures ------------------------------------------------------------------------------------


@pytest.fixture
def emulator(
    request: pytest.FixtureRequest, simulated_clock: SimulatedClock
) -> Iterator[KinovaEmulator]:
    """The emulator in its own world, on a simulated clock that the test body shares;
    indirect parametrisation overrides settings."""
    settings = {"home_deg": HOME, **getattr(request, "param", {})}
    emu = KinovaEmulator(KinovaEmulatorConfig(**settings), SimContext(), "jaco")
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()
    emu.check()


@pytest.fixture
def client(emulator: KinovaEmulator) -> Client:
    return Client(emulator.library_path)


# The library ---------------------------------------------------------------------------------

SDK_FUNCTIONS = [
    "InitAPI",
    "CloseAPI",
    "GetDevices",
    "SetActiveDevice",
    "StartControlAPI",
    "StopControlAPI",
    "SetAngularControl",
    "SetCartesianControl",
    "MoveHome",
    "InitFingers",
    "SendBasicTrajectory",
    "SendAdvanceTrajectory",
    "EraseAllTrajectories",
    "GetAngularPosition",
    "GetAngularVelocity",
    "GetAngularForce",
    "GetAngularCurrent",
    "GetCartesianPosition",
    "GetGlobalTrajectoryInfo",
]


def test_library_builds_once_into_the_cache_and_exports_the_sdk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(library.CACHE_ENV, str(tmp_path))
    path = library.build()
    assert path.is_relative_to(tmp_path) and path.is_file()
    stamp = path.stat().st_mtime_ns
    assert library.build() == path and path.stat().st_mtime_ns == stamp  # cached
    lib = ctypes.CDLL(str(path))
    for name in SDK_FUNCTIONS:
        assert hasattr(lib, name), name
    # a fresh library without a backend answers like an SDK without its comm layer
    assert lib.InitAPI() == PROTOCOL["ERROR_LOAD_COMM_DLL"]


def test_missing_compiler_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(library.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv("CC", "no-such-gcc")
    with pytest.raises(ConfigurationError, match=r"C compiler.*gcc"):
        library.build()


def test_source_ships_as_package_data() -> None:
    from importlib import resources

    assert resources.files("assistio_sims.kinova").joinpath(library.SOURCE).is_file()


def test_sdk_constants_agree_with_the_device_description() -> None:
    from assistio_sims.kinova import sdk

    for code in sdk.Result:  # ERROR_NACK_RECEIVED (CommLayer header) may be missing there
        assert PROTOCOL.get(code.name, code.value) == code.value, code.name
    assert VELOCITY == sdk.PositionType.ANGULAR_VELOCITY
    assert PROTOCOL["velocity_cartesian"] == sdk.PositionType.CARTESIAN_VELOCITY
    assert PROTOCOL["hand_position_mode"] == sdk.HandMode.POSITION_MODE
    assert ctypes.sizeof(sdk.TrajectoryPoint) == ctypes.sizeof(TrajectoryPoint) == 120
    assert ctypes.sizeof(sdk.KinovaDevice) == ctypes.sizeof(Device) == 60


# Sessions ------------------------------------------------------------------------------------


def test_init_and_devices(emulator: KinovaEmulator, client: Client) -> None:
    out = AngularPosition()
    assert client.GetAngularPosition(ctypes.byref(out)) == PROTOCOL["ERROR_API_NOT_INITIALIZED"]
    assert client.InitAPI() == OK
    devs, result = (Device * 20)(), ctypes.c_int()
    assert client.GetDevices(devs, ctypes.byref(result)) == 1
    assert result.value == OK
    assert devs[0].SerialNumber == b"PJ00000000000000001"
    assert devs[0].DeviceType == PROTOCOL["robot_type"]
    assert client.SetActiveDevice(devs[0]) == OK
    other = Device(SerialNumber=b"PJ-nobody")
    assert client.SetActiveDevice(other) == PROTOCOL["ERROR_NO_DEVICE_FOUND"]
    angles, _ = client.angular()
    assert np.allclose(angles, HOME, atol=1e-4)  # the own world starts at home
    assert client.CloseAPI() == OK
    assert client.StartControlAPI() == PROTOCOL["ERROR_API_NOT_INITIALIZED"]


def test_motion_needs_started_api_control(emulator: KinovaEmulator, client: Client) -> None:
    assert client.InitAPI() == OK
    angular_velocity = VELOCITY
    refused = client.send(angular_velocity, [10.0])
    assert refused == PROTOCOL["ERROR_FUNCTION_NOT_ACCESSIBLE"]
    assert client.StartControlAPI() == OK
    assert client.send(angular_velocity, [10.0]) == OK
    assert client.StopControlAPI() == OK
    assert client.send(angular_velocity, [10.0]) == PROTOCOL["ERROR_FUNCTION_NOT_ACCESSIBLE"]


# The controller ------------------------------------------------------------------------------


def test_angular_velocity_stream_moves_the_arm_and_stops_with_the_stream(
    emulator: KinovaEmulator, client: Client
) -> None:
    client.start()
    world = emulator.world
    command = [10.0, -5.0, 0.0, 7.5, 0.0, 20.0, -12.0]  # deg/s, within the speed limits
    expected = np.radians(np.float32(command).astype(float))
    q0 = np.array(world.state().q)
    samples: list[np.ndarray] = []
    due = clock.now()
    for _ in range(60):
        assert client.send(VELOCITY, command) == OK
        samples.append(np.array(world.state().dq))
        due += 0.01
        clock.sleep_until(due)
    last = clock.now()
    moving = [dq for dq in samples if np.any(dq != 0.0)]
    assert len(moving) == 59  # every sample after the first cycle
    for dq in moving:  # degrees/s became rad/s exactly
        assert np.allclose(dq, expected, rtol=1e-12, atol=1e-12)
    velocity, _ = client.angular("GetAngularVelocity")
    assert np.allclose(velocity, command, atol=1e-4)
    stopped = wait_for(lambda: not np.any(world.state().dq), timeout=1.0)
    assert stopped - last <= 0.05
    moved = np.degrees(np.array(world.state().q) - q0)
    # 60 points of 10 ms: 0.6 s of motion, to within one controller cycle
    assert np.allclose(moved, np.array(command) * 0.6, atol=np.abs(command) * 0.01 + 1e-9)


def test_fifo_is_bounded(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    emulator.stall(5.0)  # nothing is consumed
    size = PROTOCOL["trajectory_buffer"]
    codes = [client.send(VELOCITY, [1.0]) for _ in range(size)]
    assert set(codes) == {OK}
    assert client.send(VELOCITY, [1.0]) == PROTOCOL["ERROR_OPERATION_INCOMPLETED"]
    fifo = client.fifo()
    assert (fifo.TrajectoryCount, fifo.MaxSize, fifo.UsedPercentage) == (size, size, 100.0)
    assert client.EraseAllTrajectories() == OK
    assert client.fifo().TrajectoryCount == 0


@pytest.mark.parametrize(
    "emulator", [{"home_deg": [0.0, 52.0, 180.0, 240.0, 180.0, 120.0, 0.0]}], indirect=True
)
def test_angular_limits_and_speed_limits(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    world, model = emulator.world, emulator.world.model
    limit = np.degrees(model.velocity_limit)
    # joint 2 toward its lower limit at more than its maximum speed
    command = [0.0, -100.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert client.send(VELOCITY, command) == OK
    wait_for(lambda: world.state().dq[1] != 0.0)
    assert world.state().dq[1] == pytest.approx(-math.radians(limit[1]))
    home = emulator.settings.home_deg
    assert home is not None
    target = [*home]
    target[1] = 0.0  # below the 47 deg stop: the arm ends at the limit
    assert client.send(PROTOCOL["position_angular"], target) == OK
    wait_for(lambda: client.fifo().TrajectoryCount == 0)
    angles, _ = client.angular()
    assert angles[1] == pytest.approx(math.degrees(model.lower[1]), abs=1e-4)
    assert np.allclose(np.delete(angles, 1), np.delete(home, 1), atol=1e-3)


@pytest.mark.parametrize("emulator", [{"finger_speed": 20000.0}], indirect=True)
def test_fingers_round_trip(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    closed = PROTOCOL["finger_range"][1]
    target = [3000.0, 4500.0, 6000.0]
    assert client.send(VELOCITY, hand=PROTOCOL["hand_position_mode"], fingers=target) == OK
    wait_for(lambda: client.angular()[1] == target)
    opening = 1.0 - np.mean(target) / closed  # the world's gripper follows the fingers
    wait_for(lambda: abs(emulator.world.state().gripper - opening) < 1e-3)
    # velocity mode moves while the stream lasts and stops at the closed end
    stream(client, 0.3, kind=VELOCITY, hand=PROTOCOL["hand_velocity_mode"], fingers=[4000.0] * 3)
    clock.sleep(0.05)
    _, fingers = client.angular()
    assert fingers[2] == closed and 3000.0 < fingers[0] < closed
    assert client.InitFingers() == OK
    wait_for(lambda: client.angular()[1] == [0.0, 0.0, 0.0])


def test_cartesian_position_in_metres_and_cartesian_velocity(
    emulator: KinovaEmulator, client: Client
) -> None:
    client.start()
    model = KinematicModel.from_device("kinova-j2s7s300")
    out = CartesianPosition()
    assert client.GetCartesianPosition(ctypes.byref(out)) == OK
    pose = model.forward(np.radians(HOME))
    c = out.Coordinates
    assert np.allclose([c.X, c.Y, c.Z], pose.translation, atol=1e-6)
    # Kinova's Euler XYZ: R = Rx(ThetaX) Ry(ThetaY) Rz(ThetaZ)
    rotation = rotate("x", c.ThetaX) @ rotate("y", c.ThetaY) @ rotate("z", c.ThetaZ)
    assert np.allclose(rotation, pose.rotation, atol=1e-6)
    z0 = c.Z
    stream(client, 0.5, kind=PROTOCOL["velocity_cartesian"], cartesian=[0, 0, 0.05, 0, 0, 0])
    clock.sleep(0.05)
    assert client.GetCartesianPosition(ctypes.byref(out)) == OK
    # 0.5 s at 0.05 m/s, one point per controller cycle (float32 coordinates, one IK
    # step per cycle: 0.1 mm)
    assert out.Coordinates.Z - z0 == pytest.approx(0.025, abs=1e-4)
    assert abs(out.Coordinates.X - c.X) < 1e-3


def test_move_home(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    stream(client, 0.3, kind=VELOCITY, actuators=[20.0, 0, 0, 0, 0, 0, 30.0])
    assert client.MoveHome() == OK
    wait_for(lambda: np.allclose(client.angular()[0], HOME, atol=1e-3))


# Fault injection -----------------------------------------------------------------------------


def test_unplug(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    emulator.unplug()
    gone = PROTOCOL["ERROR_NO_DEVICE_FOUND"]
    out = AngularPosition()
    assert client.GetAngularPosition(ctypes.byref(out)) == gone
    assert client.send(VELOCITY, [5.0]) == gone
    assert client.CloseAPI() == OK
    assert client.InitAPI() == gone
    emulator.replug()
    client.start()
    assert client.send(VELOCITY, [5.0]) == OK


def test_stalled_controller_stops_the_arm(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    world = emulator.world
    stream(client, 0.1, kind=VELOCITY, actuators=[10.0])
    emulator.stall(0.3)
    stalled, stopped = clock.now(), None
    for _ in range(10):  # the stream goes on, into a controller that does not run
        assert client.send(VELOCITY, [10.0]) == OK
        if stopped is None and world.state().dq[0] == 0.0:
            stopped = clock.now()
        clock.sleep(0.01)
    assert stopped is not None and stopped - stalled <= 0.05
    assert client.fifo().TrajectoryCount >= 8  # queued, not consumed


def test_joint_fault(emulator: KinovaEmulator, client: Client) -> None:
    client.start()
    world = emulator.world
    stream(client, 0.1, kind=VELOCITY, actuators=[10.0])
    emulator.joint_fault(3)
    nack = PROTOCOL.get("ERROR_NACK_RECEIVED", 9999)  # the robot answered a NACK
    assert client.send(VELOCITY, [10.0]) == nack
    assert client.MoveHome() == nack
    wait_for(lambda: world.state().dq[0] == 0.0, timeout=0.05)
    client.angular()  # readings still work
    emulator.clear_fault()
    assert client.send(VELOCITY, [10.0]) == OK


# As a simulator ------------------------------------------------------------------------------


def test_registered_and_described(tmp_path: Path) -> None:
    assert registry.load("sim", "kinova-j2s7s300") is KinovaEmulator
    context = SimContext(tmp_path)
    emu = KinovaEmulator(KinovaEmulatorConfig(library_link="lib/sdk.so"), context, "jaco")
    emu.start()
    try:
        assert emu.library_path == tmp_path / "lib" / "sdk.so"
        assert str(emu.library_path) in emu.describe()
        # the link reaches the very same loaded library and its backend
        assert Client(emu.library_path).InitAPI() == OK
        assert emu.jaco.initialized
    finally:
        emu.stop()
    assert Client(emu.library_path).InitAPI() == PROTOCOL["ERROR_LOAD_COMM_DLL"]


def test_shared_world_must_move_the_jaco() -> None:
    context = SimContext()
    world = WorldSim(WorldSimConfig(arm="generic-6dof", scene="empty"), context, "world")
    world.start()
    context.add("world", world)
    try:
        emu = KinovaEmulator(KinovaEmulatorConfig(world="world"), context, "jaco")
        with pytest.raises(ConfigurationError, match="not the kinova-j2s7s300 arm"):
            emu.start()
    finally:
        world.stop()
