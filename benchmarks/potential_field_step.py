"""Per-step cost of the `potential-field-safety` filter against the coal queries it makes.

- **Anchor:** one bare coal distance query, the filter's control sphere to a box, with
  the functor, request and result made once, timed call by call like the step. Times
  the queries a step makes (control points x obstacles), it is the step's irreducible
  coal work.
- **Measured:** `PotentialFieldSafety.step` on frames built outside the timing, moving at
  0.05 m/s: the ADL study's arm, scene and start pose (Jaco in `adl-shelf`) with the tool
  frame alone and with two wrist links as well, and the generic 6-DoF arm over `table`.
- **Ratio** = step median / (queries x anchor median): what the kinematics, the field
  and the cut add to the queries.
- **Target:** step median <= 1 ms, a small slice of the 8.3 ms a 120 Hz tick leaves for
  every stage (the `realtime` test `test_one_step_is_cheap_enough_for_120_hz`).
  Rounds alternate (anchor, each case, anchor, ...) so machine noise hits them alike.

Printed, never asserted: the exit status is 0 either way.

    python benchmarks/potential_field_step.py [--steps 2000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from types import SimpleNamespace

import coal
import numpy as np

from assistio.context import StageContext
from assistio.filters.potential_field import PotentialFieldConfig, PotentialFieldSafety
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import ArmState, Twist

TARGET_S = 1e-3
#: The ADL study's start pose (sims/studies/adl-std-map.toml), and the generic arm's.
JACO_Q0 = [3.14159265, 2.26892803, 3.14159265, 5.23598776, 3.14159265, 3.49065850, 0.0]
GENERIC_Q0 = [0.0, -1.3, 1.2, -1.47, 1.57, 0.0]


@dataclass
class Case:
    name: str
    stage: PotentialFieldSafety
    q: np.ndarray

    @property
    def queries(self) -> int:
        return len(self.stage.settings.frames or (None,)) * len(self.stage.obstacles)


def case(name: str, device: str, scene: str, q: list[float], frames: tuple[str, ...]) -> Case:
    stage = PotentialFieldSafety(
        PotentialFieldConfig(scene=scene, frames=frames), name="safety-field"
    )
    stage.setup(StageContext(120.0, SimpleNamespace(kinematics=KinematicModel.from_device(device))))
    stage.reset()
    return Case(name, stage, np.array(q))


def time_steps(c: Case, steps: int) -> list[float]:
    frames = [
        Frame(0.0, i, state=ArmState(1.0, c.q, np.zeros(c.q.size)),
              twist=Twist(1.0, np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])))
        for i in range(steps)
    ]  # fmt: skip
    times = []
    for frame in frames:
        start = time.perf_counter()
        c.stage.step(frame)
        times.append(time.perf_counter() - start)
    return times


def time_queries(steps: int) -> list[float]:
    """The anchor: a 4 cm sphere 10 cm above a box, queried `steps` times."""
    sphere, box = coal.Sphere(0.04), coal.Box(0.3, 0.6, 0.02)
    distance = coal.ComputeDistance(sphere, box)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    point, placed = coal.Transform3s(), coal.Transform3s()
    point.setTranslation(np.array([0.0, 0.0, 0.15]))
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        result.clear()
        distance(point, placed, request, result)
        times.append(time.perf_counter() - start)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per round (2000)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (3)")
    args = parser.parse_args(argv)
    wrist = ("j2s7s300_end_effector", "j2s7s300_link_7", "j2s7s300_link_6")
    cases = [
        case("adl-shelf, Jaco, tool", "kinova-j2s7s300", "adl-shelf", JACO_Q0, ()),
        case("adl-shelf, Jaco, x3 points", "kinova-j2s7s300", "adl-shelf", JACO_Q0, wrist),
        case("table, generic-6dof, tool", "generic-6dof", "table", GENERIC_Q0, ()),
    ]
    anchor: list[float] = []
    measured: dict[str, list[float]] = {c.name: [] for c in cases}
    for _ in range(args.rounds):
        anchor += time_queries(args.steps)
        for c in cases:
            measured[c.name] += time_steps(c, args.steps)
    query = float(np.median(anchor))
    print(f"anchor: one coal distance query, median {query * 1e6:.2f} us")
    met = True
    for c in cases:
        step = float(np.median(measured[c.name]))
        ratio = step / (c.queries * query)
        met &= step <= TARGET_S
        print(
            f"  {c.name:<28} median {step * 1e6:7.1f} us  p90 "
            f"{np.percentile(measured[c.name], 90) * 1e6:7.1f} us  {c.queries:3d} queries  "
            f"{ratio:5.1f}x the queries"
        )
    print(f"target: every step median <= {TARGET_S * 1e3:g} ms: {'met' if met else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
