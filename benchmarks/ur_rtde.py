"""The ur5e driver over loopback RTDE: stream, speedl speed, command latency and watchdog
stop, in controller cycles.

The driver (plugins/assistio-ur) and the UR controller emulator (sims) run as in
tests/test_ur_driver.py, on real sockets and the real clock. **Anchor:** the emulator's
control cycle as it ran in this process, i.e. its cycle counter over the wall time of
the stream phase (2 ms when the host keeps up), so each figure is also given in cycles.

- **Stream:** zero joint speed written at 100 Hz, as a pipeline holding still, for
  `--duration` s. Ratio = packages the driver received / controller cycles in the same
  interval (target 1.000, with no timestamp gap); the rate in Hz (target 500 Hz +-1 %,
  the realtime test `test_a_500_hz_stream_for_30_s_misses_no_package`).
- **speedl:** 0.1 m/s along x for 1.5 s; the steady speed is a line fitted to the
  tool's x against the states' times after the first 0.5 s. Ratio = speed / 0.1 m/s
  (target 1 +-1 %: `test_speedl_moves_at_the_commanded_speed_within_1_percent`).
- **Latency:** `--steps` steps of joint speed, each written at a random phase of the
  cycle, until `actual_qd` shows it. Median and p95 (target median <= 4 ms, about two
  cycles: `test_command_to_state_latency_median_is_at_most_4_ms`).
- **Watchdog:** moving at 0.5 rad/s, the writes stop, as when the driver process dies or
  the pipeline stalls; time to the first package at rest, median of `--stops` (target
  <= 100 ms: `test_the_arm_stops_within_100_ms_of_the_driver_process_being_killed`).

Printed, never asserted: the exit status is 0 either way.

    python benchmarks/ur_rtde.py [--duration 10] [--steps 60] [--stops 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from assistio.messages import ArmCommand, JointCommand, Twist
from assistio.sim import SimContext
from assistio_sims.ur import UR5eEmulator, UR5eEmulatorConfig
from assistio_ur.driver import UR5e, UR5eConfig

TARGET_HZ, TARGET_REL = 500.0, 0.01
SPEEDL_MPS = 0.1
TARGET_LATENCY_S = 0.004
TARGET_STOP_S = 0.1


def joint(speed: float) -> ArmCommand:
    return ArmCommand(joint=JointCommand(time.monotonic(), np.array([0, 0, 0, 0, 0, speed])))


def stream(arm: UR5e, emulator: UR5eEmulator, seconds: float) -> tuple[int, int, int, float]:
    """(packages received, controller cycles, timestamp gaps, wall seconds)."""
    before, cycles = arm.stream_stats, emulator.cycles
    packages, gaps = before.packages, before.gaps
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        arm.write(joint(0.0))
        arm.check()
        time.sleep(0.01)
    elapsed = time.monotonic() - start
    after = arm.stream_stats
    return after.packages - packages, emulator.cycles - cycles, after.gaps - gaps, elapsed


def speedl_speed(arm: UR5e) -> float:
    """The tool's steady speed (m/s) along x while speedl commands SPEEDL_MPS along x."""
    start = arm.next_state()
    samples = []
    while (state := arm.next_state()).t - start.t < 1.5:
        twist = np.array([SPEEDL_MPS, 0.0, 0.0, 0.0, 0.0, 0.0])
        arm.write(ArmCommand(twist=Twist(time.monotonic(), twist)))
        samples.append((state.t, state.tcp_pose[0]))
    t, x = np.array(samples).T
    steady = t > t[0] + 0.5
    return float(np.polyfit(t[steady], x[steady], 1)[0])


def latencies(arm: UR5e, steps: int) -> list[float]:
    """Seconds from each write of a new joint speed to the first state that shows it."""
    rng = np.random.default_rng(6)
    found = []
    for i in range(steps):
        speed = 0.05 if i % 2 == 0 else 0.0
        for _ in range(10):  # settle at the previous speed, with a fresh watchdog
            state = arm.next_state()
            arm.write(joint(0.05 - speed))
        before = state.dq[5]
        time.sleep(rng.uniform(0.0, 0.002))
        sent = time.monotonic()
        arm.write(joint(speed))
        while abs((state := arm.next_state()).dq[5] - before) < 1e-6:
            if state.t - sent > 1.0:
                raise SystemExit("a command never showed in the state")
        found.append(state.t - sent)
    return found


def watchdog_stops(arm: UR5e, stops: int) -> list[float]:
    """Seconds from the last write, while moving, to the first state at rest."""
    found = []
    for _ in range(stops):
        for _ in range(100):  # moving steadily, commanded every cycle
            arm.next_state()
            arm.write(joint(0.5))
        last = time.monotonic()
        while np.any((state := arm.next_state()).dq):
            if state.t - last > 2.0:
                raise SystemExit("the watchdog never stopped the arm")
        found.append(state.t - last)
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="stream seconds (10)")
    parser.add_argument("--steps", type=int, default=60, help="latency steps (60)")
    parser.add_argument("--stops", type=int, default=5, help="watchdog stops (5)")
    args = parser.parse_args(argv)

    context = SimContext()
    ports = {"rtde_port": 0, "dashboard_port": 0, "script_port": 0}
    emulator = UR5eEmulator(UR5eEmulatorConfig(**ports), context, "ur")
    emulator.start()
    context.add("ur", emulator)
    try:
        with UR5e(UR5eConfig(sim="ur"), sim=context) as arm:
            arm.activate()
            packages, cycles, gaps, elapsed = stream(arm, emulator, args.duration)
            speed = speedl_speed(arm)
            lat = latencies(arm, args.steps)
            stop = watchdog_stops(arm, args.stops)
    finally:
        emulator.stop()

    cycle = elapsed / cycles
    rate = packages / elapsed
    print(f"ur5e driver <-> emulator over loopback RTDE, python {sys.version.split()[0]}")
    print(f"anchor: the emulator's control cycle in this run, {cycle * 1e3:.3f} ms "
          f"({cycles} cycles in {elapsed:.2f} s)\n")  # fmt: skip
    rate_ok = abs(rate - TARGET_HZ) / TARGET_HZ <= TARGET_REL and gaps == 0
    print(
        f"stream:   {packages} packages / {cycles} cycles = {packages / cycles:.4f}, "
        f"{gaps} timestamp gaps, {rate:.1f} Hz; target {TARGET_HZ:.0f} Hz "
        f"+-{TARGET_REL:.0%}, no gap -> {'MET' if rate_ok else 'NOT MET'}"
    )
    speed_ok = abs(speed / SPEEDL_MPS - 1.0) <= TARGET_REL
    print(
        f"speedl:   {speed:.4f} m/s for {SPEEDL_MPS} = {speed / SPEEDL_MPS:.4f}; target 1 "
        f"+-{TARGET_REL:.0%} -> {'MET' if speed_ok else 'NOT MET'}"
    )
    median, p95 = statistics.median(lat), float(np.percentile(lat, 95))
    latency_ok = median <= TARGET_LATENCY_S
    print(
        f"latency:  median {median * 1e3:.2f} ms = {median / cycle:.2f} cycles, p95 "
        f"{p95 * 1e3:.2f} ms = {p95 / cycle:.2f} cycles ({len(lat)} steps); target median "
        f"<= {TARGET_LATENCY_S * 1e3:.0f} ms -> {'MET' if latency_ok else 'NOT MET'}"
    )
    worst, typical = max(stop), statistics.median(stop)
    print(
        f"watchdog: at rest {typical * 1e3:.1f} ms = {typical / cycle:.1f} cycles after the "
        f"last write (median of {len(stop)}, worst {worst * 1e3:.1f} ms); target "
        f"<= {TARGET_STOP_S * 1e3:.0f} ms -> {'MET' if worst <= TARGET_STOP_S else 'NOT MET'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
