"""How far the recorder's log on disk lags behind what was written, against its flush
interval: what a crash (kill -9, power loss) would lose.

- **Measured:** a `Recorder` written at `--rate` Hz (frames like the runner's) for
  `--duration` s; every 50 ms the open log is read with `assistio.logs.summarize`, as
  after a crash, and the lag is (messages written - messages readable) / rate, in seconds.
- **Anchor:** the recorder's `flush_interval` (`--flush`, the default 1 s): the lag
  should stay within one interval plus the time one flush takes. Ratio = lag /
  interval; target: the worst lag <= 1.5 intervals (the `realtime` tests
  `test_at_most_one_flush_interval_is_not_yet_on_disk` and
  `test_sigkill_after_2_5_s_loses_at_most_one_flush_interval`).

Printed, never asserted: the exit status is 0 either way.

    python benchmarks/recorder_flush.py [--duration 5] [--rate 1000] [--flush 1.0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from assistio.logs import summarize
from assistio.recording import Recorder

TARGET_RATIO = 1.5
SAMPLE_EVERY_S = 0.05


def lags(path: Path, duration: float, rate: float, flush: float) -> tuple[list[float], int]:
    """Lag samples (s) while writing, and the messages the recorder dropped."""
    found = []
    with Recorder(path, flush_interval=flush) as rec:
        rec.add_channel("/frame", "bench.Frame", {"type": "object"})
        start = time.monotonic()
        written, next_sample = 0, start + SAMPLE_EVERY_S
        while (now := time.monotonic()) - start < duration:
            due = start + written / rate
            if now < due:
                time.sleep(due - now)
            rec.write("/frame", written, {"i": written, "q": np.full(7, written * 1e-3)})
            written += 1
            if time.monotonic() >= next_sample:
                channels = summarize(path).channels
                readable = channels[0].count if channels else 0
                found.append((written - readable) / rate)
                next_sample += SAMPLE_EVERY_S
        dropped = rec.dropped
    return found, dropped


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of writing (5)")
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second (1000)")
    parser.add_argument("--flush", type=float, default=1.0, help="flush interval, s (1.0)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="assistio-bench-") as tmp:
        found, dropped = lags(Path(tmp) / "run.mcap", args.duration, args.rate, args.flush)
    worst, typical = max(found), statistics.median(found)
    ratio = worst / args.flush
    print(
        f"recorder at {args.rate:.0f} Hz for {args.duration:g} s, flush every {args.flush:g} s "
        f"(the anchor), python {sys.version.split()[0]}; {len(found)} reads, {dropped} dropped"
    )
    print(
        f"on-disk lag: median {typical:.3f} s = {typical / args.flush:.2f} intervals, worst "
        f"{worst:.3f} s = {ratio:.2f} intervals; target worst <= {TARGET_RATIO:g} intervals "
        f"-> {'MET' if ratio <= TARGET_RATIO else 'NOT MET'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
