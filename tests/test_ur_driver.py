"""The ur5e driver against the UR controller emulator over loopback (the issue's Must-show).

The emulator (sims/src/assistio_sims/ur) and the driver (plugins/assistio-ur) share no
code: they agree through RTDE, the dashboard and script ports, and devices/ur5e only.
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
from assistio_ur.driver import UR5e, UR5eConfig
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


@pytest.mark.slow
def test_a_500_hz_stream_for_30_s_misses_no_package(arm: UR5e) -> None:
    arm.activate()
    start = time.monotonic()
    first = arm.stream_stats.packages
    while time.monotonic() - start < 30.0:
        arm.write(joint(0, 0, 0, 0, 0, 0))
        arm.check()
        time.sleep(0.01)
    elapsed = time.monotonic() - start
    stats = arm.stream_stats
    received = stats.packages - first
    print(
        f"\nRTDE stream: {received} packages in {elapsed:.1f} s ({received / elapsed:.1f} Hz), "
        f"{stats.gaps} timestamp gaps, {stats.missing} missing packages"
    )
    assert stats.gaps == 0 and stats.missing == 0
    assert received / elapsed == pytest.approx(500.0, rel=0.01)


def test_command_to_state_latency_median_is_at_most_4_ms(arm: UR5e) -> None:
    """Steps of joint speed from rest, each written at a random phase of the controller
    cycle (as a pipeline on its own clock does), until actual_qd shows them."""
    arm.activate()
    rng = np.random.default_rng(6)
    latencies = []
    for i in range(60):
        speed = 0.05 if i % 2 == 0 else 0.0
        for _ in range(10):  # settle at the previous speed, with a fresh watchdog
            state = arm.next_state()
            arm.write(joint(0, 0, 0, 0, 0, 0.05 - speed))
        before = state.dq[5]
        time.sleep(rng.uniform(0.0, 0.002))
        sent = time.monotonic()
        arm.write(joint(0, 0, 0, 0, 0, speed))
        while abs((state := arm.next_state()).dq[5] - before) < 1e-6:
            assert state.t - sent < 0.1, "the command never showed in the state"
        latencies.append(state.t - sent)
    median = statistics.median(latencies)
    p95 = float(np.percentile(latencies, 95))
    print(f"\ncommand-to-state latency: median {median * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms")
    assert median <= 0.004


def test_speedl_tracks_the_commanded_line_within_1_mm(arm: UR5e) -> None:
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
    assert cross.max() < 1e-3
    assert speed == pytest.approx(0.1, rel=0.01)
    assert rotation < 1e-3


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


def test_the_arm_stops_within_100_ms_of_the_driver_process_being_killed(
    emulator: UR5eEmulator, tmp_path: Path
) -> None:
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
        while time.monotonic() - killed < 0.5:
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
    assert stopped_at is not None, "the arm was still moving 0.5 s after the kill"
    stop_time = stopped_at - killed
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
    started = time.monotonic()
    result = runner.run()
    print(f"\nprotective stop: exit {result.exit_code}: {result.reason}")
    assert result.exit_code == EXIT_ERROR
    assert result.reason.startswith("ProtectiveStop: ") and "\n" not in result.reason
    assert "unlock" in result.reason
    assert max(moving) > 0.0, "the arm moved before the stop"
    assert len(moving) < 60 and time.monotonic() - started < 4.0


# Errors and the reconnect policy -------------------------------------------------------------


def test_a_protective_stop_while_active_raises_in_check_and_shows_in_faults(arm: UR5e) -> None:
    arm.activate()
    arm.write(twist(0.05, 0, 0, 0, 0, 0))
    arm.check()
    arm.sim.get("ur").protective_stop()  # type: ignore[union-attr,attr-defined]
    deadline = time.monotonic() + 0.5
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
        assert time.monotonic() - ur.read().t < 0.05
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
    time.sleep(0.2)
    with pytest.raises(DeviceFault, match="lost while active"):
        arm.check()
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
    time.sleep(0.1)
    assert not np.any(arm.read().dq)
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
