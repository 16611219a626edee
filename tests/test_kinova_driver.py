"""The jaco driver: its SDK layer against a fake library, then against the Jaco emulator.

The emulator (sims/src/assistio_sims/kinova) and the driver (plugins/assistio-kinova)
share no code: they meet at the SDK's C API, the emulator's C shim loaded with ctypes
exactly as the driver loads Kinova's library.

Every test with a stream thread runs on a simulated clock (the `simulated_clock`
fixture): the driver's stream, the emulated controller and world, and the test's own
waits and stamps all take virtual time, so rates and stop times are exact whatever the
machine's load.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from assistio import clock, config, devices
from assistio.clock import SimulatedClock
from assistio.errors import DeviceFault, DeviceNotFoundError, LifecycleError, ProtocolError
from assistio.frame import Frame
from assistio.lifecycle import State
from assistio.messages import ArmCommand, GripperCommand, JointCommand, Twist
from assistio.runner import EXIT_OK, Runner
from assistio_kinova import sdk
from assistio_kinova.driver import ENV_VAR, Jaco, JacoConfig
from assistio_kinova.errors import (
    CODES,
    KinovaDeviceFault,
    KinovaDeviceNotFound,
    KinovaError,
    KinovaProtocolError,
    error_for,
)
from assistio_kinova.sdk import HandMode, PositionType
from assistio_kinova.stream import PERIOD
from assistio_kinova.units import FingerScale, degrees, radians, values
from assistio_sims.kinova import KinovaEmulator
from fixtures.emulators import JACO_START as START
from fixtures.emulators import jaco_emulator

# A fake SDK library ---------------------------------------------------------------------------


class FakeSDK:
    """Answers every SDK function like a still arm; `codes[name]` makes one fail."""

    def __init__(self, serials: tuple[str, ...] = ("PJ00000001030703130",)) -> None:
        self.serials = serials
        self.calls: list[str] = []
        self.points: list[sdk.TrajectoryPoint] = []
        self.codes: dict[str, int] = {}
        self.angles = [180.0, 90.0, 0.0, 45.0, 270.0, 30.0, 10.0]
        self.fingers = [3400.0, 3400.0, 3400.0]
        self.active: bytes | None = None

    def __getattr__(self, name: str) -> Callable[..., int]:
        if name not in sdk.PROTOTYPES:
            raise AttributeError(name)

        def function(*args: Any) -> int:
            self.calls.append(name)
            code = self.codes.get(name, 1)
            handler = getattr(self, f"_{name}", None)
            if code == 1 and handler is not None:
                return int(handler(*args))
            return code

        return function

    def _GetDevices(self, devices: Any, result: Any) -> int:
        for i, serial in enumerate(self.serials):
            devices[i].SerialNumber = serial.encode()
        result._obj.value = 1
        return len(self.serials)

    def _SetActiveDevice(self, device: sdk.KinovaDevice) -> int:
        self.active = device.SerialNumber
        return 1

    def _GetAngularPosition(self, out: Any) -> int:
        out._obj.Actuators = sdk.AngularInfo(*self.angles)
        out._obj.Fingers = sdk.FingersPosition(*self.fingers)
        return 1

    def _SendBasicTrajectory(self, point: sdk.TrajectoryPoint) -> int:
        self.points.append(sdk.TrajectoryPoint.from_buffer_copy(point))
        return 1

    def count(self, name: str) -> int:
        return self.calls.count(name)


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch, simulated_clock: SimulatedClock) -> FakeSDK:
    library = FakeSDK()
    monkeypatch.setattr(sdk, "load", lambda path: library)
    return library


def joint(*dq: float) -> ArmCommand:
    return ArmCommand(joint=JointCommand(clock.now(), np.array(dq, dtype=float)))


# The C layout -----------------------------------------------------------------------------


def test_structures_have_the_sdk_sizes_and_field_offsets() -> None:
    sizes = {
        sdk.CartesianInfo: 24,
        sdk.AngularInfo: 28,
        sdk.FingersPosition: 12,
        sdk.AngularPosition: 40,
        sdk.CartesianPosition: 36,
        sdk.UserPosition: 76,
        sdk.Limitation: 36,
        sdk.TrajectoryPoint: 120,
        sdk.KinovaDevice: 60,
    }
    assert {s: ctypes.sizeof(s) for s in sizes} == sizes
    user = sdk.UserPosition
    assert [getattr(user, f).offset for f, _ in user._fields_] == [0, 4, 8, 32, 60, 64]
    point = sdk.TrajectoryPoint
    assert [getattr(point, f).offset for f, _ in point._fields_] == [0, 76, 80, 84]
    device = sdk.KinovaDevice
    assert [getattr(device, f).offset for f, _ in device._fields_] == [0, 20, 40, 44, 48, 52, 56]
    assert [f for f, _ in sdk.Limitation._fields_][:4] == [
        "speedParameter1", "speedParameter2", "speedParameter3", "forceParameter1"
    ]  # fmt: skip
    assert (PositionType.CARTESIAN_VELOCITY, PositionType.ANGULAR_VELOCITY) == (7, 8)
    assert (HandMode.HAND_NOMOVEMENT, HandMode.VELOCITY_MODE) == (0, 2)


# Units ------------------------------------------------------------------------------------


def test_degree_and_finger_round_trips_are_exact_at_the_float32_seam() -> None:
    rng = np.random.default_rng(5)
    wire = rng.uniform(-720.0, 720.0, 10_000).astype(np.float32)  # deg or deg/s on the wire
    back = degrees(radians(wire)).astype(np.float32)
    assert np.array_equal(back, wire)
    assert radians(np.array([90.0, 180.0, -45.0])).tolist() == [np.pi / 2, np.pi, -np.pi / 4]
    scale = FingerScale(6800.0)
    grid, scattered = np.arange(0.0, 6801.0), rng.uniform(0.01, 6800.0, 10_000)
    positions = np.concatenate([grid, scattered]).astype(np.float32)  # finger units
    openings = [scale.opening(np.full(3, p)) for p in positions]
    assert np.array_equal(np.float32([scale.position(o) for o in openings]), positions)
    assert (scale.opening(np.zeros(3)), scale.opening(np.full(3, 3400.0))) == (1.0, 0.5)
    assert scale.opening(np.full(3, 9000.0)) == 0.0  # past "closed" reads closed
    rates = rng.uniform(-2.0, 2.0, 1000).astype(np.float32)  # finger units/s on the wire
    round_trip = [scale.velocity(scale.opening_rate(float(v))) for v in rates]
    assert np.array_equal(np.float32(round_trip), rates)


# Error codes ------------------------------------------------------------------------------


def test_every_sdk_code_has_a_name_and_a_driver_error_kind() -> None:
    kinds = {KinovaDeviceNotFound: DeviceNotFoundError, KinovaDeviceFault: DeviceFault,
             KinovaProtocolError: ProtocolError}  # fmt: skip
    for code, (name, _meaning, kind) in CODES.items():
        error = error_for("MoveHome", code)
        assert type(error) is kind and isinstance(error, kinds[kind])
        assert (error.code, error.code_name) == (code, name)
        assert f"MoveHome() returned {code} ({name})" in str(error)
    assert isinstance(error_for("X", 1015), DeviceNotFoundError)
    assert isinstance(error_for("X", 9999), DeviceFault)
    assert isinstance(error_for("X", 2100), ProtocolError)
    unknown = error_for("SendBasicTrajectory", 4242)
    assert isinstance(unknown, KinovaDeviceFault) and unknown.code == 4242
    assert "returned 4242 (unknown code 4242)" in str(unknown)


def test_the_code_table_agrees_with_the_device_description() -> None:
    protocol = devices.load("kinova-j2s7s300").protocol
    described = {v: k for k, v in protocol.items() if k.isupper() and k != "NO_ERROR_KINOVA"}
    assert described and all(CODES[code][0] == name for code, name in described.items())


@pytest.mark.parametrize(
    ("function", "code", "kind"),
    [
        ("InitAPI", 1015, KinovaDeviceNotFound),
        ("SetActiveDevice", 2100, KinovaProtocolError),
        ("GetAngularPosition", 1022, KinovaDeviceFault),
        ("GetAngularForce", 31337, KinovaDeviceFault),
    ],
)
def test_a_failing_call_during_configure_is_its_driver_error_and_closes_the_api(
    fake: FakeSDK, function: str, code: int, kind: type[KinovaError]
) -> None:
    fake.codes[function] = code
    arm = Jaco(JacoConfig(library="fake"))
    with pytest.raises(kind, match=rf"{function}\(\) returned {code}") as caught:
        arm.configure()
    assert caught.value.code == code
    assert fake.count("CloseAPI") == (0 if function == "InitAPI" else 1)
    arm.close()
    assert fake.count("CloseAPI") == (0 if function == "InitAPI" else 1)


def test_a_failing_call_in_the_stream_thread_is_reraised_by_check(fake: FakeSDK) -> None:
    with Jaco(JacoConfig(library="fake")) as arm:
        arm.activate()
        arm.write(joint(0, 0, 0, 0, 0, 0, 0.1))
        arm.check()
        fake.codes["SendBasicTrajectory"] = 9999
        clock.sleep(0.05)
        nack = r"returned 9999 \(ERROR_NACK_RECEIVED\)"
        with pytest.raises(KinovaDeviceFault, match=nack) as raised:
            arm.check()
        # ERROR, and stopped on the way: FIFO erased, the still point (refused too) tried,
        # control released.
        assert fake.calls[-3:] == ["EraseAllTrajectories", "SendBasicTrajectory",
                                   "StopControlAPI"]  # fmt: skip
        assert arm.state is State.ERROR and arm.error is raised.value
        assert str(raised.value).startswith("arm: Kinova SDK SendBasicTrajectory()")
        assert arm.read().faults == (str(raised.value),)
        with pytest.raises(LifecycleError, match="arm: write while in error"):
            arm.write(joint(0, 0, 0, 0, 0, 0, 0.1))


def test_a_fault_in_activate_is_an_error_that_recover_clears(fake: FakeSDK) -> None:
    with Jaco(JacoConfig(library="fake")) as arm:
        fake.codes["StartControlAPI"] = 1022
        with pytest.raises(KinovaDeviceFault, match=r"^arm: .*StartControlAPI\(\) returned 1022"):
            arm.activate()
        assert arm.state is State.ERROR
        del fake.codes["StartControlAPI"]
        fake.calls.clear()
        arm.recover()  # the API closed and opened again
        assert fake.calls[:2] == ["CloseAPI", "InitAPI"] and arm.state is State.INACTIVE
        arm.activate()
        arm.write(joint(0.1, 0, 0, 0, 0, 0, 0))
        arm.check()


# Configuration ----------------------------------------------------------------------------


def test_a_missing_library_names_the_path_and_how_to_install_the_sdk(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    missing = tmp_path / "Kinova.API.USBCommandLayerUbuntu.so"
    monkeypatch.setenv(ENV_VAR, str(missing))
    arm = Jaco(JacoConfig())
    with pytest.raises(DeviceNotFoundError, match=r"Kinova SDK library") as caught:
        arm.configure()
    message = str(caught.value)
    assert str(missing) in message and "install Kinova's Gen2 SDK" in message
    assert ENV_VAR in message and "LD_LIBRARY_PATH" in message
    monkeypatch.delenv(ENV_VAR)
    with pytest.raises(DeviceNotFoundError, match=sdk.DEFAULT_LIBRARY):
        Jaco(JacoConfig()).configure()


def test_a_library_without_the_sdk_functions_is_a_protocol_error() -> None:
    arm = Jaco(JacoConfig(library=ctypes.util.find_library("m") or "libm.so.6"))
    with pytest.raises(ProtocolError, match="is not the Kinova Gen2 SDK"):
        arm.configure()


def test_library_and_sim_are_exclusive_and_the_serial_picks_the_arm(fake: FakeSDK) -> None:
    with pytest.raises(ValueError, match="either `library` or `sim`"):
        JacoConfig(library="a.so", sim="jaco")
    fake.serials = ("PJ1", "PJ2")
    with Jaco(JacoConfig(library="fake", serial="PJ2")) as arm:
        assert fake.active == b"PJ2"
        assert arm.device is not None
    with pytest.raises(DeviceNotFoundError, match=r"serial 'PJ3' \(found: PJ1, PJ2\)"):
        Jaco(JacoConfig(library="fake", serial="PJ3")).configure()
    fake.serials = ()
    with pytest.raises(DeviceNotFoundError, match="finds no arm"):
        Jaco(JacoConfig(library="fake")).configure()


# Streaming against the fake ---------------------------------------------------------------


def test_points_carry_deg_s_or_the_twist_and_fingers_in_velocity_mode(fake: FakeSDK) -> None:
    with Jaco(JacoConfig(library="fake")) as arm:
        state = arm.read()
        assert np.allclose(np.degrees(state.q), fake.angles) and state.gripper == 0.5
        arm.activate()
        sent = arm.write(joint(0.1, 0, 0, 0, 0, 0, -0.2))
        clock.sleep(0.03)
        point = fake.points[-1].Position
        assert point.Type == PositionType.ANGULAR_VELOCITY
        assert point.Actuators.Actuator1 == np.float32(np.degrees(0.1))
        assert point.Actuators.Actuator7 == np.float32(np.degrees(-0.2))
        assert sent.joint is not None and sent.joint.values[0] == radians(
            np.float32(np.degrees(0.1))
        )
        now = clock.now()
        arm.write(ArmCommand(twist=Twist(now, np.array([0.05, 0, 0, 0, 0, 0.3])),
                             gripper=GripperCommand(now, -0.5)))  # fmt: skip
        clock.sleep(0.03)
        point = fake.points[-1].Position
        assert point.Type == PositionType.CARTESIAN_VELOCITY
        assert (point.CartesianPosition.X, point.CartesianPosition.ThetaZ) == (
            np.float32(0.05), np.float32(0.3)
        )  # fmt: skip
        assert point.HandMode == HandMode.VELOCITY_MODE
        assert point.Fingers.Finger1 == 3400.0  # closing at half the range per second
        arm.deactivate()
        assert fake.calls[-3:] == ["EraseAllTrajectories", "SendBasicTrajectory",
                                   "StopControlAPI"]  # fmt: skip
        assert not np.any(values(fake.points[-1].Position.Actuators))
    assert fake.count("CloseAPI") == 1


def test_an_expired_command_erases_the_fifo_and_silences_the_stream(fake: FakeSDK) -> None:
    with Jaco(JacoConfig(library="fake")) as arm:
        arm.command_timeout = 0.03
        arm.activate()
        arm.write(joint(0.1, 0, 0, 0, 0, 0, 0))
        clock.sleep(0.1)
        sent = len(fake.points)
        clock.sleep(0.05)
        assert len(fake.points) == sent
        assert arm.stream_stats.expiries == 1 and fake.count("EraseAllTrajectories") == 2
        arm.write(joint(0.1, 0, 0, 0, 0, 0, 0))  # a fresh command resumes the stream
        clock.sleep(0.03)
        assert len(fake.points) > sent


def test_move_home_waits_for_the_arm_and_then_holds_still(fake: FakeSDK) -> None:
    with Jaco(JacoConfig(library="fake", home_on_activate=True)) as arm:
        arm.activate()
        clock.sleep(PERIOD)  # one cycle of the stream
        assert fake.count("MoveHome") == 1
        assert fake.calls.index("MoveHome") < fake.calls.index("SendBasicTrajectory")
        arm.move_home()
        assert fake.count("MoveHome") == 2
        arm.check()


# Against the emulator ---------------------------------------------------------------------

@pytest.fixture
def emulator(simulated_clock: SimulatedClock) -> Iterator[KinovaEmulator]:
    with jaco_emulator() as emu:
        yield emu


@pytest.fixture
def jaco(emulator: KinovaEmulator) -> Iterator[Jaco]:
    with Jaco(JacoConfig(sim="jaco"), sim=emulator.context) as arm:
        yield arm
    assert not emulator.jaco.control and not emulator.jaco.initialized  # released, closed


class Probe:
    """Samples the emulated world's joint speed every millisecond, in its own thread."""

    def __init__(self, emulator: KinovaEmulator) -> None:
        self.world = emulator.world
        self.samples: list[tuple[float, float]] = []
        self._stop = clock.Event("the probe to stop")
        self._thread = clock.Thread(target=self._run, name="probe", daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((clock.now(), float(np.abs(self.world.state().dq).max())))
            self._stop.wait(0.001)

    def at_rest_since(self) -> float | None:
        """When the arm last came to rest (and stayed), or None if it still moves."""
        rest = None
        for t, speed in self.samples:
            if speed > 0.0:
                rest = None
            elif rest is None:
                rest = t
        return rest

    def __enter__(self) -> Probe:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def stream_for(arm: Jaco, seconds: float, command: Callable[[], ArmCommand]) -> float:
    """Write like a 100 Hz pipeline (absolute deadlines), checking the driver every tick;
    returns the time of the last write."""
    due = clock.now()
    for _ in range(round(seconds / PERIOD)):
        written = clock.now()
        arm.write(command())
        arm.check()
        due += PERIOD
        clock.sleep_until(due)
    return written


def test_the_velocity_stream_runs_at_100_hz(jaco: Jaco, emulator: KinovaEmulator) -> None:
    jaco.activate()
    clock.sleep(0.05)
    consumed, sent, start = emulator.jaco.consumed, jaco.stream_stats.points, clock.now()
    stream_for(jaco, 2.0, lambda: joint(0, 0, 0, 0, 0, 0, 0.2))
    elapsed = clock.now() - start
    consumed = emulator.jaco.consumed - consumed
    sent = jaco.stream_stats.points - sent
    print(
        f"\nstream: {sent} points sent, {consumed} consumed by the emulated controller over "
        f"{elapsed:.2f} s; FIFO {emulator.jaco.fifo_count} points, "
        f"{jaco.stream_stats.resyncs} resyncs"
    )
    assert elapsed == pytest.approx(2.0, abs=1e-9)
    assert (sent, consumed) == (200, 200)  # 100 Hz on virtual time: no jitter to allow for
    assert jaco.stream_stats.resyncs == 0
    assert emulator.jaco.fifo_count <= 1  # nothing queues up behind the arm


def test_the_arm_stops_within_50_ms_of_the_stream_stopping(
    jaco: Jaco, emulator: KinovaEmulator
) -> None:
    jaco.command_timeout = 0.03
    jaco.activate()
    with Probe(emulator) as probe:
        last_write = stream_for(jaco, 0.5, lambda: joint(0, 0, 0, 0, 0, 0, 0.3))
        clock.sleep(0.25)
    last_point = jaco.stream_stats.last_sent
    rest = probe.at_rest_since()
    assert last_point is not None and rest is not None, "the arm never stopped"
    assert max(s for t, s in probe.samples if t < last_write) == pytest.approx(0.3)
    print(
        f"\nstop: arm at rest {(rest - last_point) * 1e3:.1f} ms after the last point, "
        f"{(rest - last_write) * 1e3:.1f} ms after the last write (command_timeout "
        f"{jaco.command_timeout * 1e3:.0f} ms)"
    )
    assert rest - last_point <= 0.05
    assert jaco.command_timeout <= rest - last_write <= jaco.command_timeout + 0.05
    assert jaco.stream_stats.expiries == 1


def test_angle_velocity_and_finger_round_trips_are_exact(
    jaco: Jaco, emulator: KinovaEmulator
) -> None:
    wire = np.float32(np.degrees(emulator.world.state().q))  # what GetAngularPosition carries
    assert np.array_equal(np.float32(np.degrees(jaco.read().q)), wire)
    assert np.allclose(jaco.read().q, START, atol=1e-6)
    jaco.command_timeout = 0.03
    jaco.activate()
    sent = jaco.write(joint(0, 0, np.radians(10.0), 0, 0, 0, 0))
    assert sent.joint is not None and np.degrees(sent.joint.values[2]) == pytest.approx(10.0)
    closing = GripperCommand(clock.now(), -0.25)
    stream_for(jaco, 0.3, lambda: ArmCommand(
        joint=JointCommand(clock.now(), sent.joint.values),  # type: ignore[union-attr]
        gripper=GripperCommand(clock.now(), closing.velocity),
    ))  # fmt: skip
    moving = jaco.robot_state()
    assert moving.dq[2] == sent.joint.values[2]  # 10 deg/s, bit for bit
    assert moving.finger_rates.tolist() == [1700.0] * 3  # 0.25 of 6800 units per second
    assert jaco.fingers.opening_rate(1700.0) == closing.velocity
    clock.sleep(0.1)  # the command expires and the arm stops
    state = jaco.robot_state()
    assert not np.any(state.dq) and not np.any(state.finger_rates)
    assert np.array_equal(np.float32([jaco.fingers.position(state.gripper)] * 3),
                          np.float32(state.fingers))  # fmt: skip
    assert 0.85 < state.gripper < 0.95
    assert emulator.world.state().gripper == pytest.approx(state.gripper, abs=1e-6)


def test_sdk_error_codes_from_the_emulator_become_driver_errors_and_recover_clears_them(
    jaco: Jaco, emulator: KinovaEmulator
) -> None:
    jaco.activate()
    jaco.write(joint(0, 0, 0, 0, 0, 0, 0.1))
    emulator.joint_fault(3)
    clock.sleep(0.05)
    with pytest.raises(KinovaDeviceFault, match=r"SendBasicTrajectory\(\) returned 9999 "
                       r"\(ERROR_NACK_RECEIVED\)") as fault:  # fmt: skip
        jaco.check()
    print(f"\njoint fault: {fault.value}")
    assert jaco.state is State.ERROR
    emulator.clear_fault()
    emulator.unplug()
    with pytest.raises(KinovaDeviceNotFound, match=r"returned 1015 \(ERROR_NO_DEVICE_FOUND\)"):
        jaco.read()
    with pytest.raises(KinovaDeviceNotFound, match="1015"):
        jaco.recover()  # still unplugged: ERROR again, with the new fault
    assert jaco.state is State.ERROR and "1015" in str(jaco.error)
    emulator.replug()
    jaco.recover()
    assert jaco.state is State.INACTIVE
    jaco.activate()
    stream_for(jaco, 0.1, lambda: joint(0, 0, 0, 0, 0, 0, 0.2))
    assert jaco.read().dq[6] == pytest.approx(0.2, rel=1e-6)
    jaco.deactivate()  # the SDK is global: the next arm's CloseAPI closes it for this one
    other = Jaco(JacoConfig(sim="jaco", serial="PJ99"), sim=emulator.context)
    with pytest.raises(DeviceNotFoundError, match=r"serial 'PJ99' \(found: PJ0+1\)"):
        other.configure()
    assert isinstance(error_for("GetAngularPosition", 2101), KinovaProtocolError)


PIPELINE = """
[pipeline]
rate = 100
max_command_age = 0.05
status = false
clock = "simulated"

[sim.world]
arm = "kinova-j2s7s300"
scene = "empty"
q0 = {q0}

[sim.jaco]
plugin = "kinova-j2s7s300"
world = "world"

[interface]
plugin = "scripted"
rate_hz = 100
steps = [{{ t = 0.0, channels = [0.5, 0.0, 0.3, 0.0, 0.0, 0.0] }}]

[[filters]]
plugin = "axes-to-twist"
linear_scale = 0.1

[arm]
plugin = "jaco"
sim = "jaco"
"""


def test_a_pipeline_moves_the_jaco_along_the_twist_and_shuts_down_cleanly(
    tmp_path: Path,
) -> None:
    path = tmp_path / "jaco.toml"
    path.write_text(PIPELINE.format(q0=START))
    runner = Runner(config.load(path), duration=1.5)
    poses: list[np.ndarray] = []
    controllers: list[Any] = []

    def watch(frame: Frame, sent: ArmCommand) -> None:
        poses.append(runner.arm.robot_state().tool[:3])  # type: ignore[union-attr]
        controllers[:] = [runner.sims[1].jaco]  # type: ignore[attr-defined]

    runner.on_tick = watch
    result = runner.run()
    assert result.exit_code == EXIT_OK, result.reason
    assert result.timing is not None
    moved = poses[-1] - poses[50]
    speed = moved / ((len(poses) - 51) / 100.0)
    print(
        f"\npipeline: {result.reason}, {len(poses)} ticks, tool moved "
        f"{np.round(moved * 1e3, 1).tolist()} mm ({np.round(speed, 3).tolist()} m/s, "
        f"commanded [0.05, 0, 0.03])"
    )
    assert speed == pytest.approx([0.05, 0.0, 0.03], abs=0.005)
    assert result.shutdown_errors == []
    controller = controllers[0]  # deactivated (FIFO erased, control released), then closed
    assert (controller.fifo_count, controller.control, controller.initialized) == (0, False, False)
