"""The demo's loop rate on the real clock, against a bare fixed-rate loop; and its speed
on the simulated clock, against real time.

- **Real clock.** Measured: the README's demo (`sims/demo/demo.toml`: scripted operator,
  `axes-to-twist`, safety stage, ideal arm, 1 kHz world thread, recording on) run by
  `Runner`; its rate is ticks / span from the runner's own `CycleTimer`. Anchor: a bare
  Python loop at the same rate and for the same time (absolute deadlines, `time.sleep`,
  no work), which shows what the host's scheduler gives any fixed-rate loop right now.
  Rounds are interleaved (bare, demo, bare, ...) so load hits both alike. Ratio = demo
  rate / bare rate. Target: the demo within 2 % of its configured 100 Hz (the `realtime`
  test `test_the_demo_keeps_100_hz_within_2_percent_on_the_real_clock`).
- **Simulated clock.** The same demo with `[pipeline] clock = "simulated"`: virtual
  seconds per wall second (anchor: real time). Target: faster than real time (> 1x).

Printed, never asserted: the exit status is 0 either way.

    python benchmarks/loop_rate.py [--duration 10] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from assistio import config as pipeline_config
from assistio.runner import Runner

DEMO = Path(__file__).resolve().parents[1] / "sims" / "demo" / "demo.toml"
TARGET_REL = 0.02


def demo_config(clock: str, base_dir: Path) -> pipeline_config.PipelineConfig:
    text = DEMO.read_text().replace("[pipeline]\n", f'[pipeline]\nclock = "{clock}"\n', 1)
    return pipeline_config.parse(text, base_dir / "demo.toml")


def run_demo(
    cfg: pipeline_config.PipelineConfig, duration: float, log: Path
) -> tuple[float, float]:
    """(loop rate in Hz on the run's clock, wall seconds the run took)."""
    started = time.monotonic()
    result = Runner(cfg, duration=duration, record=log).run()
    wall = time.monotonic() - started
    if result.exit_code != 0 or result.timing is None:
        raise SystemExit(f"the demo failed: {result.reason}")
    return 1.0 / result.timing.mean_period_s, wall


def run_bare(rate: float, duration: float) -> float:
    """The anchor: ticks / span of a fixed-rate loop that does nothing."""
    period = 1.0 / rate
    first = deadline = time.monotonic()
    end = first + duration
    ticks, last = 0, first
    while True:
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now = time.monotonic()
        if now >= end:
            break
        if now - deadline > period:
            deadline = now  # re-phase as CycleTimer does
        deadline += period
        ticks, last = ticks + 1, now
    return (ticks - 1) / (last - first)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per run (10)")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds (2)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="assistio-bench-") as tmp:
        base = Path(tmp)
        real = demo_config("real", base)
        simulated = demo_config("simulated", base)
        rate = real.pipeline.rate
        log = base / "demo.mcap"
        run_demo(real, 0.5, log)  # warm-up: imports, pinocchio, zstd
        print(f"demo loop rate at {rate:.0f} Hz, {args.duration:g} s per run, python "
              f"{sys.version.split()[0]}\n")  # fmt: skip
        print(f"{'round':>5s} {'bare loop Hz':>13s} {'demo Hz':>9s} {'ratio':>7s}")
        bare_rates, demo_rates = [], []
        for round_no in range(1, args.rounds + 1):
            bare = run_bare(rate, args.duration)
            demo, _ = run_demo(real, args.duration, log)
            bare_rates.append(bare)
            demo_rates.append(demo)
            print(f"{round_no:5d} {bare:13.2f} {demo:9.2f} {demo / bare:6.3f}x")
        bare, demo = statistics.median(bare_rates), statistics.median(demo_rates)
        error = abs(demo - rate) / rate
        verdict = "MET" if error < TARGET_REL else "NOT MET"
        print(
            f"\nreal clock: demo {demo:.2f} Hz, bare loop {bare:.2f} Hz, ratio "
            f"{demo / bare:.3f}x; target |demo - {rate:.0f}| / {rate:.0f} < {TARGET_REL:.0%}: "
            f"{error:.2%} -> {verdict}"
        )
        sim_rate, wall = run_demo(simulated, args.duration, log)
        speed = args.duration / wall
        print(
            f"simulated clock: {args.duration:g} s of the demo in {wall:.2f} s of wall time "
            f"({sim_rate:.2f} Hz on virtual time), {speed:.2f}x real time; target > 1x: "
            f"{'MET' if speed > 1.0 else 'NOT MET'}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
