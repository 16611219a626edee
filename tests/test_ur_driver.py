"""The ur5e driver against the UR controller emulator over loopback (the issue's Must-show).

The emulator (sims/src/assistio_sims/ur) and the driver (plugins/assistio-ur) share no
code: they agree through RTDE, the dashboard and script ports, and devices/ur5e only.

Both run on real sockets and the real clock. CI checks what they do (the stream is
whole and in order, commands reach the state, the watchdog stops the arm, speedl
keeps to its line); the figures (500 Hz for 30 s, 4 ms latency, 100 ms stop, speedl
within 1 % of its speed) are `realtime` tests, and benchmarks/ur_rtde.py reports them
against the emulator's own cycle.
"""

from __future__ import annotations

import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from assistio import config
from assistio.errors import DeviceFault
from assistio.frame import Frame
from assistio.lifecycle import State
from assistio.messages import ArmCommand, JointCommand, Twist
from assistio.runner import EXIT_ERROR, Runner
from assistio_sims.ur import UR5eEmulator
from assistio_ur.client import RTDEClient
from assistio_ur.driver import UR5e, UR5eConfig, URState
from assistio_ur.faults import EmergencyStop, LocalControl, ProtectiveStop
from fixtures.emulators import ur_emulator
from pipelines import UR_PIPELINE


@pytest.fixture
def emulator() -> Iterator[UR5eEmulator]:
    with ur_emulator() as emu:
        yield emu


@pytest.fixture
def arm(emulator: UR5eEmulator) -> Iterator[UR5e]:
    with UR5e(UR5eConfig(sim="ur"), sim=emulator.context) as ur:
        yield ur


def joint(*dq: float) -> ArmCommand:
    return ArmCommand(joint=JointCommand(time.monotonic(), np.array(dq, dtype=float)))


def twist(*v: float) -> ArmCommand:
    return ArmCommand(twist=Twist(time.monotonic(), np.array(v, dtype=float)))


# Must show ----------------------------------------------------------------------------------


def _stream(arm: UR5e, seconds: float) -> tuple[list[URState], float]:
    """Hold still for `seconds` as a 100 Hz pipeline would, keeping every state the
    driver saw; returns them and the wall time it took."""
    arm.activate()
    states: list[URState] = []
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        arm.write(joint(0, 0, 0, 0, 0, 0))
        arm.check()
        states.append(arm.next_state())
        time.sleep(0.01)
    return states, time.monotonic() - start


def test_the_rtde_stream_is_whole_and_in_order(arm: UR5e) -> None:
    first = arm.stream_stats.packages
    states, _ = _stream(arm, 1.0)
    stats = arm.stream_stats
    cycles = np.diff([s.timestamp for s in states]) / 0.002  # the controller's 2 ms cycle
    assert np.all(cycles >= 1.0 - 1e-6)  # in order, never the same package twice
    assert np.allclose(cycles, np.round(cycles), atol=1e-6)  # on the controller's clock
    assert stats.packages - first >= len(states)
    # Lost packages (stats.missing) are a figure: the emulator skips cycles only when the
    # host starves it for 0.5 s, which a loaded CI machine does (realtime test below).


@pytest.mark.realtime
def test_a_500_hz_stream_for_30_s_misses_no_package(arm: UR5e) -> None:
    first = arm.stream_stats.packages
    _, elapsed = _stream(arm, 30.0)
    stats = arm.stream_stats
    received = stats.packages - first
    print(
        f"\nRTDE stream: {received} packages in {elapsed:.1f} s ({received / elapsed:.1f} Hz), "
        f"{stats.gaps} timestamp gaps, {stats.missing} missing packages"
    )
    assert stats.gaps == 0 and stats.missing == 0
    assert received / elapsed == pytest.approx(500.0, rel=0.01)


def _command_to_state_latencies(arm: UR5e, steps: int) -> list[float]:
    """Steps of joint speed from rest, each written at a random phase of the controller
    cycle (as a pipeline on its own clock does), until actual_qd shows them."""
    arm.activate()
    rng = np.random.default_rng(6)
    latencies = []
    for i in range(steps):
        speed = 0.05 if i % 2 == 0 else 0.0
        for _ in range(10):  # settle at the previous speed, with a fresh watchdog
            state = arm.next_state()
            arm.write(joint(0, 0, 0, 0, 0, 0.05 - speed))
        before = state.dq[5]
        time.sleep(rng.uniform(0.0, 0.002))
        sent = time.monotonic()
        arm.write(joint(0, 0, 0, 0, 0, speed))
        while abs((state := arm.next_state()).dq[5] - before) < 1e-6:
            assert state.t - sent < 1.0, "the command never showed in the state"
        assert (state.dq[5] - before) * (speed - before) > 0  # towards the new speed
        latencies.append(state.t - sent)
    return latencies


def test_every_command_shows_in_the_state(arm: UR5e) -> None:
    assert len(_command_to_state_latencies(arm, 10)) == 10


@pytest.mark.realtime
def test_command_to_state_latency_median_is_at_most_4_ms(arm: UR5e) -> None:
    latencies = _command_to_state_latencies(arm, 60)
    median = statistics.median(latencies)
    p95 = float(np.percentile(latencies, 95))
    print(f"\ncommand-to-state latency: median {median * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms")
    assert median <= 0.004


def _speedl_along_x(arm: UR5e) -> tuple[float, float, float]:
    """speedl at 0.1 m/s along x for 1.5 s: the largest cross-track error (m), the
    steady speed along the line (m/s) and the largest tool rotation (rad)."""
    arm.activate()
    direction = np.array([1.0, 0.0, 0.0])
    start = arm.next_state()
    p0, r0 = start.tcp_pose[:3].copy(), pin.exp3(start.tcp_pose[3:])
    samples = []
    while (state := arm.next_state()).t - start.t < 1.5:
        arm.write(twist(*(0.1 * direction), 0, 0, 0))
        samples.append((state.t, state.tcp_pose.copy()))
    arm.deactivate()
    t = np.array([s[0] for s in samples])
    p = np.array([s[1][:3] for s in samples]) - p0
    along = p @ direction
    cross = np.linalg.norm(p - np.outer(along, direction), axis=1)
    steady = t > t[0] + 0.5
    speed = np.polyfit(t[steady], along[steady], 1)[0]
    rotation = max(np.linalg.norm(pin.log3(r0.T @ pin.exp3(s[1][3:]))) for s in samples)
    print(
        f"\nspeedl 0.1 m/s: cross-track error max {cross.max() * 1e3:.3f} mm, "
        f"speed {speed:.4f} m/s, travelled {along[-1] * 1e3:.1f} mm, rotation {rotation:.2e} rad"
    )
    return float(cross.max()), float(speed), float(rotation)


def test_speedl_tracks_the_commanded_line_within_1_mm(arm: UR5e) -> None:
    cross, speed, rotation = _speedl_along_x(arm)
    assert cross < 1e-3 and rotation < 1e-3  # the path: the host's load cannot bend it
    # Forward along the line; how fast in wall time is a figure (realtime test below):
    # a world thread starved for more than 50 ms skips those steps, and the arm lags.
    assert speed > 0.0


@pytest.mark.realtime
def test_speedl_moves_at_the_commanded_speed_within_1_percent(arm: UR5e) -> None:
    _, speed, _ = _speedl_along_x(arm)
    assert speed == pytest.approx(0.1, rel=0.01)


_CHILD = """
import sys, time
import numpy as np
from assistio.messages import ArmCommand, JointCommand
from assistio_ur.driver import UR5e, UR5eConfig
rtde, dashboard, script = (int(p) for p in sys.argv[1:4])
arm = UR5e(UR5eConfig(rtde_port=rtde, dashboard_port=dashboard, script_port=script))
arm.configure()
arm.activate()
print("active", flush=True)
while True:
    arm.next_state()
    arm.write(ArmCommand(joint=JointCommand(time.monotonic(), np.array([0, 0, 0, 0, 0, 0.5]))))
"""


def _stop_time_after_killing_the_driver(emulator: UR5eEmulator, window: float) -> float:
    """Seconds from SIGKILL of a moving driver's process to the arm at rest (for good)."""
    observer = RTDEClient("127.0.0.1", emulator.rtde_port)
    observer.negotiate()
    observer.setup_outputs(["timestamp", "actual_qd"], 500.0)
    observer.start()
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, *map(str, (emulator.rtde_port, emulator.dashboard_port,
                                                  emulator.script_port))],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "active"
        deadline = time.monotonic() + 5.0
        while abs(observer.wait_package(1.0).values[1][5]) < 0.49:  # type: ignore[index]
            assert time.monotonic() < deadline, "the driver never moved the arm"
        for _ in range(50):  # moving steadily, commanded every cycle
            observer.wait_package(1.0)
        killed = time.monotonic()
        child.send_signal(signal.SIGKILL)
        stopped_at = None
        while time.monotonic() - killed < window:
            package = observer.wait_package(1.0)
            still = not np.any(package.values[1])
            if still and stopped_at is None:
                stopped_at = package.t
            elif not still:
                stopped_at = None
    finally:
        child.kill()
        child.wait()
        observer.close()
    assert stopped_at is not None, f"the arm was still moving {window} s after the kill"
    return stopped_at - killed


def test_the_arm_stops_when_the_driver_process_is_killed(emulator: UR5eEmulator) -> None:
    assert _stop_time_after_killing_the_driver(emulator, window=2.0) > 0.0


@pytest.mark.realtime
def test_the_arm_stops_within_100_ms_of_the_driver_process_being_killed(
    emulator: UR5eEmulator,
) -> None:
    stop_time = _stop_time_after_killing_the_driver(emulator, window=0.5)
    print(f"\nwatchdog: arm at rest {stop_time * 1e3:.1f} ms after SIGKILL of the driver")
    assert stop_time <= 0.1


def test_a_protective_stop_ends_the_pipeline_as_a_device_fault(tmp_path: Path) -> None:
    path = tmp_path / "ur5e.toml"
    path.write_text(UR_PIPELINE)
    runner = Runner(config.load(path), duration=5.0)
    moving: list[float] = []

    def stop_after_moving(frame: Frame, sent: ArmCommand) -> None:
        assert frame.state is not None
        moving.append(float(np.abs(frame.state.dq).max()))
        if len(moving) == 50:
            runner.sims[0].protective_stop("test: collision")  # type: ignore[attr-defined]

    runner.on_tick = stop_after_moving
    result = runner.run()
    print(f"\nprotective stop: exit {result.exit_code}: {result.reason}")
    assert result.exit_code == EXIT_ERROR
    assert result.reason.startswith("ProtectiveStop: ") and "\n" not in result.reason
    assert "unlock" in result.reason
    assert max(moving) > 0.0, "the arm moved before the stop"
    assert len(moving) < 150  # ended by the stop, within a second of ticks (not at 5 s)


# Errors and the reconnect policy -------------------------------------------------------------


def test_a_protective_stop_while_active_raises_in_check_and_shows_in_faults(arm: UR5e) -> None:
    arm.activate()
    arm.write(twist(0.05, 0, 0, 0, 0, 0))
    arm.check()
    arm.sim.get("ur").protective_stop()  # type: ignore[union-attr,attr-defined]
    deadline = time.monotonic() + 2.0  # a hang guard
    with pytest.raises(ProtectiveStop, match="protective stop"):
        while time.monotonic() < deadline:
            arm.next_state()
            arm.check()
    assert "safety PROTECTIVE_STOP" in arm.read().faults


def test_after_a_protective_stop_recover_works_once_it_is_unlocked() -> None:
    with ur_emulator(unlock_delay=0.0) as emu, UR5e(
        UR5eConfig(sim="ur"), sim=emu.context
    ) as ur:
        ur.activate()
        for _ in range(20):
            ur.next_state()
            ur.write(joint(0, 0, 0, 0, 0, 0.2))
        emu.protective_stop("test: collision")
        with pytest.raises(ProtectiveStop):
            for _ in range(50):
                ur.next_state()
                ur.check()
        assert ur.state is State.ERROR and isinstance(ur.error, ProtectiveStop)
        with pytest.raises(ProtectiveStop, match="unlock"):
            ur.recover()  # still stopped: the controller refuses, the arm stays in ERROR
        assert ur.state is State.ERROR
        assert emu.controller.unlock_protective_stop()  # the cause inspected and removed
        ur.recover()
        assert (ur.state, ur.error) == (State.INACTIVE, None)
        ur.activate()
        for _ in range(100):
            ur.next_state()
            ur.write(joint(0, 0, 0, 0, 0, 0.2))
        ur.check()
        assert ur.read().dq[5] == pytest.approx(0.2)
        assert ur.robot_state().script_running


@pytest.mark.parametrize(
    ("inject", "error", "match"),
    [
        (lambda emu: emu.set_remote_control(False), LocalControl, "Remote Control"),
        (lambda emu: emu.emergency_stop(), EmergencyStop, "emergency stop"),
        (lambda emu: emu.protective_stop(), ProtectiveStop, "unlock"),
    ],
    ids=["local-control", "emergency-stop", "protective-stop"],
)
def test_configure_refuses_a_robot_that_cannot_be_commanded(
    emulator: UR5eEmulator, inject: object, error: type[DeviceFault], match: str
) -> None:
    inject(emulator)  # type: ignore[operator]
    ur = UR5e(UR5eConfig(sim="ur"), sim=emulator.context)
    with pytest.raises(error, match=match):
        ur.configure()
    ur.close()


def test_a_connection_lost_while_inactive_is_reestablished(
    emulator: UR5eEmulator,
) -> None:
    with UR5e(UR5eConfig(sim="ur", reconnect_backoff=0.05), sim=emulator.context) as ur:
        emulator.disconnect_clients()
        deadline = time.monotonic() + 3.0
        while ur.reconnects == 0:
            assert time.monotonic() < deadline, "no reconnect"
            time.sleep(0.01)
        ur.check()
        reconnected = time.monotonic()
        assert ur.next_state().t >= reconnected  # the new connection streams
        ur.activate()
        ur.write(joint(0, 0, 0, 0, 0, 0.1))
        ur.check()


def test_a_controller_that_stays_away_is_an_error_until_it_is_back_and_recovered() -> None:
    with ur_emulator() as emu:
        ur = UR5e(
            UR5eConfig(sim="ur", reconnect_attempts=2, reconnect_backoff=0.01), sim=emu.context
        )
        ur.configure()
        emu.stop()  # the controller goes away while the arm is inactive
        deadline = time.monotonic() + 5.0
        with pytest.raises(DeviceFault, match="2 reconnect attempts failed"):
            while time.monotonic() < deadline:
                ur.check()
                time.sleep(0.01)
        assert ur.state is State.ERROR
        emu.start()  # back, on new ports: recover asks the emulator again
        ur.recover()
        ur.activate()
        for _ in range(50):
            ur.next_state()
            ur.write(joint(0, 0, 0, 0, 0, 0.1))
        ur.check()
        assert ur.read().dq[5] == pytest.approx(0.1)
        ur.close()


def test_a_connection_lost_while_active_is_a_fault_and_never_resumed(arm: UR5e) -> None:
    arm.activate()
    arm.write(joint(0, 0, 0, 0, 0, 0.1))
    arm.sim.get("ur").disconnect_clients()  # type: ignore[union-attr,attr-defined]
    deadline = time.monotonic() + 2.0  # a hang guard: the receive thread notices first
    with pytest.raises(DeviceFault, match="lost while active"):
        while time.monotonic() < deadline:
            arm.check()
            time.sleep(0.01)
    assert arm.reconnects == 0 and arm.state is State.ERROR


def test_a_stalled_stream_while_active_is_a_fault(arm: UR5e) -> None:
    arm.activate()
    arm.sim.get("ur").stall(0.5)  # type: ignore[union-attr,attr-defined]
    time.sleep(0.2)
    with pytest.raises(DeviceFault, match="no RTDE data"):
        arm.check()


def test_deactivate_stops_the_arm_and_close_is_idempotent(arm: UR5e) -> None:
    arm.activate()
    for _ in range(100):
        arm.next_state()
        arm.write(joint(0, 0, 0, 0, 0, 0.3))
    assert arm.read().dq[5] == pytest.approx(0.3)
    arm.deactivate()
    deadline = time.monotonic() + 2.0  # a hang guard: the stop takes a few cycles
    while np.any(arm.next_state().dq):
        assert time.monotonic() < deadline, "still moving after deactivate"
    arm.close()
    arm.close()


def test_dropped_packages_are_counted_as_timestamp_gaps(arm: UR5e) -> None:
    before = arm.stream_stats.missing
    arm.sim.get("ur").drop_packages(3)  # type: ignore[union-attr,attr-defined]
    for _ in range(20):
        arm.next_state()
    stats = arm.stream_stats
    assert (stats.gaps, stats.missing - before) == (1, 3)


def test_a_second_driver_on_the_same_registers_is_refused(arm: UR5e) -> None:
    second = UR5e(UR5eConfig(sim="ur"), sim=arm.sim)
    with pytest.raises(DeviceFault, match=r"IN_USE.*another RTDE client"):
        second.configure()
    second.close()
    arm.check()  # the first one is unaffected


def test_a_powered_off_robot_is_powered_on_only_when_asked() -> None:
    with ur_emulator(robot_mode="power_off") as emu:
        refused = UR5e(UR5eConfig(sim="ur"), sim=emu.context)
        with pytest.raises(DeviceFault, match=r"POWER_OFF.*power_on = true"):
            refused.configure()
        refused.close()
        with UR5e(UR5eConfig(sim="ur", power_on=True), sim=emu.context) as ur:
            assert ur.robot_state().robot_mode == 7 and ur.robot_state().script_running
