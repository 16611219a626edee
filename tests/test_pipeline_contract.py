"""What the pipeline guarantees around its filters: read-only views of the devices, the
signals each stage may write, the age limits each arm can hold, and impedance only
within described limits. Every case ends in a refusal or a named stop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistio import config
from assistio.errors import ConfigurationError
from assistio.filter import ArmView, InterfaceView
from assistio.frame import Frame
from assistio.lifecycle import Lifecycle
from assistio.messages import ArmCommand, is_fresh
from assistio.pipeline import check_chain
from assistio.runner import EXIT_ERROR, EXIT_OK, Runner
from fixtures.chain_filters import ContextProbe
from pipelines import pipeline

FIXTURE = "fixtures.chain_filters"


def _filter(name: str, **options: object) -> str:
    lines = [f'[[filters]]\nplugin = "{FIXTURE}:{name}"']
    lines += [f"{key} = {value!r}" for key, value in options.items()]
    return "\n".join(lines) + "\n"


def test_filters_see_read_only_views_and_no_simulator(tmp_path: Path) -> None:
    ContextProbe.seen.clear()
    cfg = pipeline(tmp_path, _filter("ContextProbe"), clock="simulated")
    states: list[object] = []
    runner = Runner(cfg, duration=0.05)
    runner.on_tick = lambda frame, sent: states.append(ContextProbe.seen[0].arm.state)
    assert runner.run().exit_code == EXIT_OK
    context = ContextProbe.seen[0]
    assert isinstance(context.arm, ArmView) and isinstance(context.interface, InterfaceView)
    # No reference to a driver: nothing on the views leads to a device.
    for view in (context.arm, context.interface):
        for attr in (*type(view).__slots__, "write", "activate", "read", "close"):
            value = getattr(view, attr, None)
            assert not isinstance(value, Lifecycle) and not hasattr(value, "write"), attr
    assert not hasattr(context, "sim")
    assert context.arm.capabilities.dof == 6 and context.arm.kinematics.model.nq == 6
    assert context.interface.info.rate_hz == 100.0
    assert context.services.base_dir == tmp_path
    # The view follows the measured state tick by tick.
    assert len(states) >= 3 and states[-1] is not states[0]


@pytest.mark.parametrize(("name", "signal"), [("StateRewriter", "state"),
                                              ("SampleRewriter", "sample")])  # fmt: skip
def test_check_refuses_a_filter_that_writes_what_the_devices_measured(
    tmp_path: Path, name: str, signal: str
) -> None:
    with pytest.raises(ConfigurationError, match=f"writes {signal}: what the devices measured"):
        check_chain(pipeline(tmp_path, _filter(name)))


def test_check_refuses_two_unrelated_writers_of_one_command(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="writes twist, which axes-to-twist already"):
        check_chain(pipeline(tmp_path, _filter("SecondTwist")))


def test_an_undeclared_write_stops_the_run_on_the_first_tick(tmp_path: Path) -> None:
    sent: list[ArmCommand] = []
    runner = Runner(pipeline(tmp_path, _filter("SneakyGripper")), duration=1.0)
    runner.on_tick = lambda frame, command: sent.append(command)
    result = runner.run()
    assert result.exit_code == EXIT_ERROR
    assert result.reason == (
        "ContractViolation: filter sneakygripper changed gripper, which it does not declare "
        "in its writes (twist)"
    )
    assert sent == []  # nothing of that tick reached the arm


def test_a_wall_clock_stamped_command_never_moves_the_arm(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path, _filter("WallClockTwist"), clock="simulated")
    runner = Runner(cfg, duration=0.3)
    frames: list[tuple[Frame, ArmCommand]] = []
    runner.on_tick = lambda frame, command: frames.append((frame, command))
    result = runner.run()
    assert result.exit_code == EXIT_OK
    assert [e.kind for e in result.events] == ["bad-timestamp"]
    assert "in the future" in result.events[0].message
    assert result.events[0].source == "wallclocktwist"
    assert all(command.stop for _, command in frames)
    q = [frame.state.q for frame, _ in frames]
    assert np.allclose(q[-1], q[0])


@pytest.mark.parametrize(
    ("where", "key", "value"),
    [
        ("pipeline", "max_command_age", 0.5),
        ("safety", "max_sample_age", 0.5),
        ("safety", "max_state_age", 0.5),
    ],
)
def test_an_age_limit_above_the_arms_hold_is_refused(
    tmp_path: Path, where: str, key: str, value: float
) -> None:
    cfg = pipeline(tmp_path, max_age=value if key == "max_command_age" else 0.05,
                   extra=f"\n[safety]\n{key} = {value}\n" if where == "safety" else "")  # fmt: skip
    with pytest.raises(ConfigurationError) as err:
        check_chain(cfg)
    message = str(err.value)
    hold = "0.5 s is longer than generic-6dof may hold a command (0.2 s"
    assert f"[{where}] {key}: {hold}" in message
    assert "max_command_hold" in message and "\n" not in message


def test_a_loop_slower_than_the_arms_hold_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"\[pipeline\] rate: one period \(0.250 s\)"):
        check_chain(pipeline(tmp_path, rate=4.0, max_age=0.1))


def test_default_age_limits_are_capped_by_the_hold(tmp_path: Path) -> None:
    ages = check_chain(pipeline(tmp_path, rate=10.0, max_age=0.2)).ages
    assert ages.command == 0.2 and ages.sample == 0.2 and ages.state == 0.2
    ages = check_chain(pipeline(tmp_path, rate=100.0, max_age=0.05)).ages
    assert (ages.command, ages.sample) == (0.05, 0.05)
    assert ages.state == pytest.approx(0.05)


IMPEDANCE_PIPELINE = """
[pipeline]
rate = 100.0

[interface]
plugin = "scripted"
steps = [{{ t = 0.0, channels = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}]

[[filters]]
plugin = "fixtures.chain_filters:StateToImpedance"

[arm]
plugin = "fixtures.chain_filters:ImpedanceArm"
device = "{device}"
"""


def test_check_refuses_impedance_for_an_arm_described_without_impedance_limits(
    tmp_path: Path,
) -> None:
    path = tmp_path / "impedance.toml"
    path.write_text(IMPEDANCE_PIPELINE.format(device="ur5e"))
    with pytest.raises(ConfigurationError, match="has no cartesian impedance limits"):
        check_chain(config.load(path))
    path.write_text(IMPEDANCE_PIPELINE.format(device="generic-6dof"))
    assert check_chain(config.load(path)).commands == ("impedance",)


def test_a_driver_never_holds_a_future_stamped_command() -> None:
    """The Jaco's stream re-sends its held command only while `is_fresh`: a wall-clock
    stamp, far ahead of the monotonic clock, is not fresh 1000 s later, nor now."""
    from assistio_kinova.stream import Held, PositionType

    now = 100.0
    wall = 1.7e9
    held = Held(PositionType.ANGULAR_VELOCITY, np.full(7, 5.0), wall, 0.0, wall)
    assert held.point(now, 0.05) is None and held.point(now + 1000.0, 0.05) is None
    fresh = Held(PositionType.ANGULAR_VELOCITY, np.full(7, 5.0), now, 0.0, now)
    assert fresh.point(now + 0.01, 0.05) is not None
    assert fresh.point(now + 0.06, 0.05) is None
    assert [is_fresh(t, now, 0.05) for t in (now, now - 0.05, now - 0.051, now + 1e-6,
                                              float("nan"), float("inf"))] == [
        True, True, False, False, False, False
    ]  # fmt: skip
