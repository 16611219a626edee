"""The typed signals for the remaining systems: a tracked pose from the interface, a wrench
and sensor arrays from the arm, a world of goals and objects from `scene-world`; each
checked for a producer by `assistio check` and recorded with its schema."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from assistio import config, logs
from assistio.errors import ConfigurationError
from assistio.filter import PipelineServices, StageContext
from assistio.filters.scene_world import SceneWorld, SceneWorldConfig
from assistio.frame import Frame
from assistio.messages import Goal, World
from assistio.pipeline import check_chain
from assistio.runner import EXIT_OK, Runner
from assistio.schemas import FRAME_SCHEMA

FIXTURE = "fixtures.chain_filters"
INTERFACE = """
[interface]
plugin = "{interface}"
steps = [{{ t = 0.0, channels = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}]
"""
SCRIPTED = INTERFACE.format(interface="scripted")
POSE = '[interface]\nplugin = "fixtures.chain_filters:PoseInterface"\n'
TWIST = '[[filters]]\nplugin = "axes-to-twist"\n'
SENSING = f'[arm]\nplugin = "{FIXTURE}:SensingArm"\n'
WORLD_SIM = """
[sim.world]
arm = "generic-6dof"
scene = "table"
"""
IDEAL = '[arm]\nplugin = "ideal-arm"\n'
JOINT = '[[filters]]\nplugin = "fixtures.chain_filters:ZeroJoint"\n'


def _load(tmp_path: Path, *parts: str) -> config.PipelineConfig:
    path = tmp_path / "signals.toml"
    path.write_text("[pipeline]\nrate = 100.0\nstatus = false\n" + "".join(parts))
    return config.load(path)


def _reader(name: str) -> str:
    return f'[[filters]]\nplugin = "{FIXTURE}:{name}"\n'


@pytest.mark.parametrize(
    ("reader", "missing"),
    [("ReadsPose", "pose"), ("ReadsSensors", "sensors, wrench"), ("ReadsWorld", "world")],
)
def test_a_signal_without_a_producer_is_refused(tmp_path: Path, reader: str,
                                                missing: str) -> None:  # fmt: skip
    cfg = _load(tmp_path, SCRIPTED, TWIST, _reader(reader), WORLD_SIM, IDEAL)
    with pytest.raises(ConfigurationError, match=f"reads {missing}, which no earlier stage"):
        check_chain(cfg)


def test_the_devices_produce_pose_wrench_and_sensors(tmp_path: Path) -> None:
    cfg = _load(tmp_path, POSE, _reader("ReadsPose"), _reader("ReadsSensors"), JOINT, SENSING)
    report = check_chain(cfg)
    assert [stage[1] for stage in report.stages[:2]] == [("pose",), ("sensors", "wrench")]
    frames: list[Frame] = []
    runner = Runner(cfg, duration=0.05, record=tmp_path / "run.mcap")
    runner.on_tick = lambda frame, sent: frames.append(frame)
    result = runner.run()
    assert result.exit_code == EXIT_OK, result.reason
    frame = frames[-1]
    assert frame.pose is frame.sample.pose and frame.pose.valid
    assert frame.wrench is frame.state.wrench and frame.wrench.frame == "tool0"
    assert frame.sensors["skin"].values.tolist() == [0.3, 0.12]
    recorded = [m for _, _, m in logs.iter_messages(tmp_path / "run.mcap", ["/frame"])][-1]
    assert recorded["sample"]["pose"]["position"] == [0.1, 0.2, 0.3]
    assert recorded["sample"]["pose"]["valid"] is True
    assert recorded["state"]["wrench"] == {"t": frame.wrench.t, "frame": "tool0",
                                           "values": [0.0, 0.0, -5.0, 0.0, 0.0, 0.0]}  # fmt: skip
    assert recorded["state"]["sensors"]["skin"]["kind"] == "proximity"
    state_schema = FRAME_SCHEMA["properties"]["state"]["properties"]
    assert {"wrench", "sensors", "tau"} <= state_schema.keys()


def test_scene_world_publishes_goals_and_obstacles(tmp_path: Path) -> None:
    flt = SceneWorld(SceneWorldConfig(scene="table", goals=("obstacle",), ignore=("fl*",)),
                     name="world")  # fmt: skip
    flt.setup(StageContext(100.0, services=PipelineServices(tmp_path)))
    frame = Frame(2.5, 0)
    flt.step(frame)
    world = frame.world
    assert isinstance(world, World) and world.t == 2.5
    assert world.goals == (world.goals[0],) and isinstance(world.goals[0], Goal)
    assert world.goals[0].name == "obstacle"
    assert world.goals[0].pose.position.tolist() == [0.55, -0.25, 0.44]
    # rpy (0, 0, 0.3) as a quaternion x y z w
    assert world.goals[0].pose.orientation == pytest.approx(
        [0.0, 0.0, np.sin(0.15), np.cos(0.15)]
    )
    assert [(o.name, o.shape, o.size) for o in world.objects] == [
        ("table", "box", (0.6, 1.0, 0.04))
    ]
    json.dumps(world.to_json(), default=lambda a: a.tolist())


def test_scene_world_refuses_an_unknown_goal(tmp_path: Path) -> None:
    flt = SceneWorld(SceneWorldConfig(scene="table", goals=("cup",)), name="world")
    with pytest.raises(ConfigurationError, match="goals: the scene has no object or region 'cup'"):
        flt.setup(StageContext(100.0, services=PipelineServices(tmp_path)))


def test_the_world_reaches_a_reader_and_the_log(tmp_path: Path) -> None:
    world = '[[filters]]\nplugin = "scene-world"\nscene = "table"\ngoals = ["obstacle"]\n'
    cfg = _load(tmp_path, SCRIPTED, world, _reader("ReadsWorld"), TWIST, WORLD_SIM, IDEAL)
    check_chain(cfg)
    result = Runner(cfg, duration=0.05, record=tmp_path / "run.mcap").run()
    assert result.exit_code == EXIT_OK, result.reason
    recorded = next(m for _, _, m in logs.iter_messages(tmp_path / "run.mcap", ["/frame"]))
    logged = recorded["stages"]["scene-world"]["world"]
    assert logged["goals"][0]["name"] == "obstacle"
    assert [o["name"] for o in logged["objects"]] == ["floor", "table"]
