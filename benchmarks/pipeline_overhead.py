"""Per-tick overhead of the runner at 1 kHz, against a bare loop doing the same I/O.

Anchor: a bare Python loop, equally fixed-rate (absolute deadlines, ``time.sleep``),
that does what the pipeline's devices must do every tick and nothing else:
``interface.read()``, ``arm.read()``, build a joint-velocity command from the channels,
``arm.write(command)``, on the same scripted interface, ideal arm and simulated world.

Measured, in one run and interleaved (bare, off, on, bare, off, on, ...):

- ``runner, rec off``: ``assistio.runner.Runner`` with a joint-velocity command stage
  and 4 pass-through filters, recording off;
- ``runner, rec on``: the same pipeline recording every frame to a temporary MCAP file;
- ``twist + IK, rec on`` (for information): ``axes-to-twist`` instead of the joint
  stage, so the safety stage runs the damped-least-squares inverse kinematics.

Work per tick is what the runner's ``CycleTimer`` measures (from the tick's start after
the sleep to ``end_work()``, recording included); the bare loop times itself the same
way. Overhead = runner median - bare median; ratio = runner median / bare median.
The target (1 kHz, 4 pass-through filters, recording on: median overhead <= 100 µs and
<= 3x the bare loop) is printed, never asserted: the exit status is 0 either way.

A short extra run with timing wrappers gives a rough breakdown of the runner's tick.

    python benchmarks/pipeline_overhead.py [--duration 5] [--rounds 2] [--profile]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import gc
import io
import pstats
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from assistio import config as pipeline_config
from assistio.filter import Filter
from assistio.frame import Frame
from assistio.messages import ArmCommand, ArmState, InterfaceSample, JointCommand
from assistio.plugin import PluginConfig
from assistio.runner import Runner
from assistio.sim import SimContext
from assistio_sims.ideal_arm import IdealArm
from assistio_sims.scripted import ScriptedInterface
from assistio_sims.world import WorldSim

RATE_HZ = 1000.0
PASSTHROUGH_FILTERS = 4
JOINT_SCALE = 0.2  # rad/s per unit channel
TARGET_OVERHEAD_US = 100.0
TARGET_RATIO = 3.0

# The module is imported by name from the pipeline (``plugin = "module:Class"``).
_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))
_MODULE = Path(__file__).stem


# --------------------------------------------------------------------------- the command stage


class ChannelsToJointConfig(PluginConfig):
    scale: float = JOINT_SCALE


class ChannelsToJoint(Filter):
    """joint velocity_i = scale * channel_i: the command the ideal arm takes natively."""

    Config = ChannelsToJointConfig
    reads = ("sample",)
    writes = ("joint",)

    def __init__(self, config: ChannelsToJointConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self._scale = config.scale

    def step(self, frame: Frame) -> None:
        sample = frame.sample
        if sample is not None:
            frame.joint = JointCommand(frame.t, sample.channels * self._scale)


# --------------------------------------------------------------------------- the pipeline

_BASE = f"""
[pipeline]
rate = {RATE_HZ}
status = false

[sim.world]
arm = "generic-6dof"
scene = "empty"
rate_hz = {RATE_HZ}
q0 = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]

[interface]
plugin = "scripted"
rate_hz = {RATE_HZ}
loop = true
loop_gap = 1.0
steps = [
  {{ t = 0.0, channels = [0.5, -0.4, 0.3, -0.2, 0.1, 0.25] }},
  {{ t = 1.0, channels = [-0.5, 0.4, -0.3, 0.2, -0.1, -0.25] }},
]

[arm]
plugin = "ideal-arm"
"""

_JOINT_STAGE = f"""
[[filters]]
plugin = "{_MODULE}:ChannelsToJoint"
name = "to-joint"
scale = {JOINT_SCALE}
"""

_TWIST_STAGE = """
[[filters]]
plugin = "axes-to-twist"
name = "to-twist"
linear_scale = 0.1
angular_scale = 0.5
"""


def pipeline_toml(stage: str) -> str:
    passthrough = "".join(
        f'\n[[filters]]\nplugin = "passthrough"\nname = "pass-{i}"\n'
        for i in range(PASSTHROUGH_FILTERS)
    )
    return _BASE + stage + passthrough


def parse(stage: str, base_dir: Path) -> pipeline_config.PipelineConfig:
    return pipeline_config.parse(pipeline_toml(stage), base_dir / "pipeline_overhead.toml")


# --------------------------------------------------------------------------- measurements


class Result:
    """Per-tick work times (µs) of one run, and its overruns."""

    def __init__(self, name: str, work_us: np.ndarray, overruns: int, note: str = "") -> None:
        self.name = name
        self.work_us = work_us
        self.overruns = overruns
        self.note = note

    @property
    def ticks(self) -> int:
        return int(self.work_us.size)

    def median(self) -> float:
        return float(np.median(self.work_us))

    def p99(self) -> float:
        return float(np.percentile(self.work_us, 99))


def run_bare(config: pipeline_config.PipelineConfig, duration: float) -> Result:
    """The anchor: the same devices, read and written directly in a fixed-rate loop."""
    context = SimContext(config.base_dir)
    (world_stage,) = config.sims
    world = WorldSim(world_stage.options, context, world_stage.name)
    world.start()
    context.add(world_stage.name, world)
    interface = ScriptedInterface(config.interface.options, sim=context)  # type: ignore[arg-type]
    arm = IdealArm(config.arm.options, sim=context)  # type: ignore[arg-type]
    period = config.pipeline.period
    scale = JOINT_SCALE
    clock = time.monotonic
    work = np.empty(int(duration * RATE_HZ) + 16)
    ticks = overruns = 0
    try:
        interface.configure()
        arm.configure()
        arm.command_timeout = config.pipeline.command_age_limit
        interface.activate()
        arm.activate()
        deadline = start = clock()
        end = start + duration
        while True:
            delay = deadline - clock()
            if delay > 0:
                time.sleep(delay)
            t = clock()
            if t >= end or ticks >= work.size:
                break
            if t - deadline > period:
                overruns += 1
                deadline = t
            deadline += period
            sample = interface.read()
            arm.read()
            arm.write(ArmCommand(joint=JointCommand(t, sample.channels * scale)))
            work[ticks] = (clock() - t) * 1e6
            ticks += 1
    finally:
        if arm.state.name == "ACTIVE":
            arm.deactivate()
        arm.close()
        interface.close()
        world.stop()
    return Result("bare loop", work[:ticks], overruns)


class _RecordingRunner(Runner):
    """A Runner that also keeps every tick's work time (the value its histogram gets)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.work_us: list[float] = []
        timer, end_work, work = self.timer, self.timer.end_work, self.work_us

        def keep() -> float:
            last = end_work()
            work.append(last * 1e6)
            return last

        timer.end_work = keep  # type: ignore[method-assign]


def run_runner(
    name: str,
    config: pipeline_config.PipelineConfig,
    duration: float,
    record: Path | None,
    runner_cls: type[Runner] = _RecordingRunner,
) -> tuple[Result, Runner]:
    runner = runner_cls(config, duration=duration, record=record)
    result = runner.run()
    if result.exit_code != 0:
        raise SystemExit(f"{name}: the runner failed: {result.reason}")
    work = np.asarray(getattr(runner, "work_us", []), dtype=float)
    note = ""
    recorder = runner.recorder
    if recorder is not None and recorder.dropped:
        note = f"{recorder.dropped} messages dropped"
    if result.events:
        kinds = sorted({e.kind for e in result.events})
        note = (note + "; " if note else "") + "safety events: " + ", ".join(kinds)
    return Result(name, work, runner.timer.overruns, note), runner


# --------------------------------------------------------------------------- breakdown


class _Parts:
    """Accumulated seconds per named part, and how many times each ran."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.active = False

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        seconds, calls, clock = self.seconds, self.calls, time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                seconds[name] += clock() - t0
                calls[name] += 1

        return timed


def _wrapper_cost_us(parts: _Parts) -> float:
    """What one timed call adds outside the timed span (lands in 'runner bookkeeping')."""

    def noop() -> None:
        return None

    timed = parts.wrap("__calibration__", noop)
    n = 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        noop()
    bare = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(n):
        timed()
    wrapped = time.perf_counter() - t0
    inside = parts.seconds.pop("__calibration__")
    parts.calls.pop("__calibration__")
    return max(wrapped - bare - inside, 0.0) / n * 1e6


@contextlib.contextmanager
def _patched_classes(parts: _Parts) -> Iterator[None]:
    """Time the frame serialisation the runner does (class attributes, restored after)."""
    targets = [
        (InterfaceSample, "to_json", "record: sample/state/command to_json"),
        (ArmState, "to_json", "record: sample/state/command to_json"),
        (ArmCommand, "to_json", "record: sample/state/command to_json"),
    ]
    originals = [(cls, attr, cls.__dict__[attr]) for cls, attr, _ in targets]
    try:
        for cls, attr, label in targets:
            setattr(cls, attr, parts.wrap(label, cls.__dict__[attr]))
        yield
    finally:
        for cls, attr, fn in originals:
            setattr(cls, attr, fn)


def _instrumented_runner(parts: _Parts) -> type[Runner]:
    class Instrumented(_RecordingRunner):
        def _start(self) -> None:
            super()._start()
            wrap = parts.wrap
            assert self.interface is not None and self.arm is not None
            interface, arm, safety = self.interface, self.arm, self.safety
            interface.read = wrap("interface.read", interface.read)  # type: ignore[method-assign]
            arm.read = wrap("arm.read", arm.read)  # type: ignore[method-assign]
            arm.write = wrap("arm.write", arm.write)  # type: ignore[method-assign]
            safety.step = wrap("safety.step", safety.step)  # type: ignore[method-assign]
            safety._check = wrap(  # type: ignore[method-assign]
                "  safety: checks (time, shape, finite)", safety._check
            )
            safety._limit = wrap("  safety: limits", safety._limit)  # type: ignore[method-assign]
            kin = safety.kinematics
            with contextlib.suppress(AttributeError, TypeError):
                kin.twist_to_joint_velocity = wrap(  # type: ignore[method-assign]
                    "    safety: IK (twist -> joint velocity)", kin.twist_to_joint_velocity
                )
            interface.check = wrap("device/sim checks", interface.check)  # type: ignore[method-assign]
            arm.check = wrap("device/sim checks", arm.check)  # type: ignore[method-assign]
            for sim in self.sims:
                sim.check = wrap("device/sim checks", sim.check)  # type: ignore[method-assign]
            for flt in self.filters:
                label = "filter: passthrough" if flt.name.startswith("pass-") else "filter: command"
                flt.step = wrap(label, flt.step)  # type: ignore[method-assign]
            if self.recorder is not None:
                self.recorder.write = wrap(  # type: ignore[method-assign]
                    "record: Recorder.write (enqueue)", self.recorder.write
                )
            parts.seconds.clear()
            parts.calls.clear()

    return Instrumented


def breakdown(name: str, config: pipeline_config.PipelineConfig, duration: float, record: Path):
    parts = _Parts()
    cost_us = _wrapper_cost_us(parts)
    with _patched_classes(parts):
        result, runner = run_runner(name, config, duration, record, _instrumented_runner(parts))
    ticks = max(result.ticks, 1)
    mean_total = float(np.mean(result.work_us)) if result.ticks else float("nan")
    print(f"\nbreakdown: {name}, {result.ticks} ticks, mean work {mean_total:.1f} µs per tick")
    print(f"  {'part':44s} {'µs/tick':>8s} {'calls/tick':>10s} {'share':>6s}")
    top_level = 0.0
    wrapped_calls = 0
    for part, seconds in parts.seconds.items():
        per_tick = seconds / ticks * 1e6
        calls = parts.calls[part] / ticks
        wrapped_calls += parts.calls[part]
        if not part.startswith(" "):
            top_level += per_tick
        share = per_tick / mean_total * 100
        print(f"  {part:44s} {per_tick:8.1f} {calls:10.1f} {share:5.0f}%")
    inflation = cost_us * wrapped_calls / ticks
    rest = mean_total - top_level - inflation
    print(
        f"  {'runner bookkeeping (the rest)':44s} {rest:8.1f} {'':10s} "
        f"{rest / mean_total * 100:5.0f}%"
    )
    print(
        f"  (timing wrappers add ~{cost_us:.2f} µs per call, {inflation:.1f} µs per tick, "
        "taken out of the rest; nested rows are part of the row above)"
    )
    del runner


# --------------------------------------------------------------------------- report


def _row(result: Result, bare: Result | None) -> str:
    median = result.median()
    if bare is None or result is bare:
        overhead, ratio = "", ""
    else:
        overhead = f"{median - bare.median():+.1f}"
        ratio = f"{median / bare.median():.2f}x"
    return (
        f"{result.name:28s} {result.ticks:7d} {median:9.1f} {result.p99():8.1f} "
        f"{result.overruns:8d} {overhead:>10s} {ratio:>7s}  {result.note}"
    )


def _pooled(name: str, results: list[Result]) -> Result:
    work = np.concatenate([r.work_us for r in results])
    notes = "; ".join(sorted({r.note for r in results if r.note}))
    return Result(name, work, sum(r.overruns for r in results), notes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per run (5)")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds (2)")
    parser.add_argument(
        "--breakdown", type=float, default=2.0, help="seconds of the breakdown runs (2; 0: none)"
    )
    parser.add_argument(
        "--profile", action="store_true", help="also cProfile a recording-on run (main thread)"
    )
    args = parser.parse_args(argv)
    duration = args.duration

    with tempfile.TemporaryDirectory(prefix="assistio-bench-") as tmp:
        base = Path(tmp)
        joint = parse(_JOINT_STAGE, base)
        twist = parse(_TWIST_STAGE, base)
        log = base / "run.mcap"

        # Warm up every code path once (imports, caches, pinocchio, zstd) before timing.
        run_bare(joint, 0.3)
        run_runner("warm-up", joint, 0.3, log)
        run_runner("warm-up", twist, 0.3, log)

        print(
            f"pipeline overhead at {RATE_HZ:.0f} Hz: scripted interface -> command stage + "
            f"{PASSTHROUGH_FILTERS} passthrough filters -> safety -> ideal-arm "
            f"(world at {RATE_HZ:.0f} Hz)"
        )
        print(
            f"python {sys.version.split()[0]}, {duration:g} s per run, {args.rounds} interleaved "
            "rounds; work = tick start to end of work (recording included), µs\n"
        )
        header = (
            f"{'variant':28s} {'ticks':>7s} {'median':>9s} {'p99':>8s} {'overruns':>8s} "
            f"{'overhead':>10s} {'ratio':>7s}"
        )
        print(header)
        print("-" * len(header))
        runs: dict[str, list[Result]] = defaultdict(list)
        for round_no in range(1, args.rounds + 1):
            gc.collect()
            bare = run_bare(joint, duration)
            bare.name = f"bare loop #{round_no}"
            off, _ = run_runner(f"runner, rec off #{round_no}", joint, duration, None)
            on, _ = run_runner(f"runner, rec on #{round_no}", joint, duration, log)
            for key, result in (("bare", bare), ("off", off), ("on", on)):
                runs[key].append(result)
                print(_row(result, bare))
        gc.collect()
        ik, _ = run_runner("twist + IK, rec on (info)", twist, duration, log)
        print("-" * len(header))
        bare_all = _pooled("bare loop (all rounds)", runs["bare"])
        off_all = _pooled("runner, rec off (all)", runs["off"])
        on_all = _pooled("runner, rec on (all)", runs["on"])
        for result in (bare_all, off_all, on_all, ik):
            print(_row(result, bare_all))

        overhead = on_all.median() - bare_all.median()
        ratio = on_all.median() / bare_all.median()
        ok_overhead = overhead <= TARGET_OVERHEAD_US
        ok_ratio = ratio <= TARGET_RATIO
        verdict = "MET" if ok_overhead and ok_ratio else "NOT MET"
        print(
            f"\ntarget (1 kHz, {PASSTHROUGH_FILTERS} passthrough filters, recording on): "
            f"median overhead {overhead:.1f} µs <= {TARGET_OVERHEAD_US:.0f} µs "
            f"{'yes' if ok_overhead else 'no'}; ratio {ratio:.2f}x <= {TARGET_RATIO:.0f}x "
            f"{'yes' if ok_ratio else 'no'} -> {verdict} "
            f"(runner median work {on_all.median():.1f} µs, bare {bare_all.median():.1f} µs)"
        )

        if args.breakdown > 0:
            breakdown("joint velocity, rec on", joint, args.breakdown, log)
            breakdown("twist + IK, rec on", twist, args.breakdown, log)

        if args.profile:
            profiler = cProfile.Profile()
            profiler.enable()
            run_runner("profile", joint, duration, log)
            profiler.disable()
            out = io.StringIO()
            stats = pstats.Stats(profiler, stream=out).sort_stats("tottime")
            stats.print_stats(25)
            print("\ncProfile of a recording-on run (main thread, sorted by own time):")
            print(out.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
