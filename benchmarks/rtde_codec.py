"""RTDE data-package encode + decode rate: the assistio-ur codec against plain `struct`.

Recipe: the ur5e driver's output recipe (timestamp, actual_q, actual_qd,
actual_TCP_pose, actual_TCP_force, robot_mode, safety_mode, runtime_state,
speed_scaling and the control script's two output registers), 70 scalars in 11 fields.

- **Anchor:** one precompiled ``struct.Struct`` for the whole packet (header, recipe
  id, fields): ``pack`` of the flat values, then ``unpack`` of the bytes. No checks and
  no regrouping of vectors: the least any Python decoder can do.
- **Measured:** ``Recipe.encode`` of the grouped values (vectors as tuples), then
  ``rtde.parse_packet`` (header checks) and ``Recipe.decode`` (size and recipe id
  checks, vectors regrouped into tuples).

Rounds are interleaved (anchor, codec, anchor, ...) so machine noise hits both alike;
the ratio is codec rate / anchor rate of the medians. Target: ratio >= 1/3, i.e. the
header, size and recipe-id checks and the regrouping of vectors cost at most twice the
bare packing; printed, never asserted. (At 500 Hz either is far below 1 % of a core.)

    python benchmarks/rtde_codec.py [--packages 100000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import struct
import time
from collections.abc import Callable

from assistio_ur import rtde
from assistio_ur.rtde import Recipe

TARGET_RATIO = 1 / 3
FIELDS = [
    ("timestamp", "DOUBLE", 1234.5),
    ("actual_q", "VECTOR6D", (0.0, -1.57, 1.57, -1.57, -1.57, 0.0)),
    ("actual_qd", "VECTOR6D", (0.01, -0.02, 0.03, 0.0, 0.0, 0.1)),
    ("actual_TCP_pose", "VECTOR6D", (0.4, -0.1, 0.3, 3.14, 0.0, 0.0)),
    ("actual_TCP_force", "VECTOR6D", (1.0, -2.0, 3.0, 0.1, 0.2, 0.3)),
    ("robot_mode", "INT32", 7),
    ("safety_mode", "INT32", 1),
    ("runtime_state", "UINT32", 2),
    ("speed_scaling", "DOUBLE", 1.0),
    ("output_int_register_24", "INT32", 1),
    ("output_int_register_25", "INT32", 4242),
]


def codec_loop(n: int) -> Callable[[], None]:
    recipe = Recipe(1, [f[0] for f in FIELDS], [f[1] for f in FIELDS])
    values = [f[2] for f in FIELDS]
    encode, decode, parse = recipe.encode, recipe.decode, rtde.parse_packet

    def run() -> None:
        for _ in range(n):
            decode(parse(encode(values))[1])

    return run


def struct_loop(n: int) -> Callable[[], None]:
    fmt = ">HBB" + "".join(rtde.FIELD_TYPES[f[1]] for f in FIELDS)
    packet = struct.Struct(fmt)
    flat: list[float | int] = [packet.size, ord("U"), 1]
    for _, _, value in FIELDS:
        flat.extend(value if isinstance(value, tuple) else (value,))
    pack, unpack = packet.pack, packet.unpack

    def run() -> None:
        for _ in range(n):
            unpack(pack(*flat))

    return run


def rate(run: Callable[[], None], n: int) -> float:
    start = time.perf_counter()
    run()
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--packages", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    n = args.packages
    loops = {"struct (anchor)": struct_loop(n), "assistio-ur codec": codec_loop(n)}
    for run in loops.values():  # warm-up
        run()
    rates: dict[str, list[float]] = {name: [] for name in loops}
    for _ in range(args.rounds):
        for name, run in loops.items():
            rates[name].append(rate(run, n))
    print(f"RTDE DATA_PACKAGE encode+decode, {len(FIELDS)} fields, {n} packages x {args.rounds}")
    for name, values in rates.items():
        median = statistics.median(values)
        print(
            f"  {name:18s} {median / 1e3:8.1f} k packages/s  {1e6 / median:6.2f} µs each  "
            f"(rounds {', '.join(f'{v / 1e3:.0f}k' for v in values)})"
        )
    anchor, codec = (statistics.median(v) for v in rates.values())
    ratio = codec / anchor
    load = 500.0 / codec * 100.0
    print(f"  ratio codec/struct {ratio:.2f} (target >= {TARGET_RATIO:.2f}: "
          f"{'met' if ratio >= TARGET_RATIO else 'NOT met'}); 500 Hz costs {load:.2f} % of a core")


if __name__ == "__main__":
    main()
