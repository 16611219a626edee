"""The ADL shelf task (interface-aware paper, Fig. 6): scene, grasping by attachment, monitor.

The Jaco is driven directly through the world (resolved-rate control of the tool towards
poses in front of and inside the shelf), the way a perfect operator would.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from assistio import registry
from assistio.errors import ConfigurationError
from assistio.kinematics import KinematicModel
from assistio.scene import Region, Scene
from assistio.sim import SimContext
from assistio_sims.adl import AdlTask, AdlTaskConfig, AdlTaskSim, Outcome, tilt_deg
from assistio_sims.collision import CollisionChecker
from assistio_sims.grasp import Grasp, GraspConfig, GraspEvent
from assistio_sims.world import World, WorldSim, WorldSimConfig

Q0_DEG = [180.0, 130.0, 180.0, 300.0, 180.0, 200.0, 0.0]
Q0 = np.radians(Q0_DEG)
RATE = 200.0  # Hz: coarse enough to keep the file fast, fine enough for 2 cm boards
CUP = (0.65, 0.0, 0.582)  # the cup's centre on the upper level
PLACE = (0.65, 0.16, 0.264)  # its centre standing 4 mm above the lower-left floor
OUTSIDE = (0.30, 0.0, 0.62)  # in front of the shelf, above the table


@pytest.fixture(scope="module")
def model() -> KinematicModel:
    return KinematicModel.from_device("kinova-j2s7s300")


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.load("adl-shelf")


def hand(position: tuple[float, float, float], *, flipped: bool = False) -> pin.SE3:
    """The tool pointing into the shelf (+x), the fingers closing along y.

    The grasped cup's axis lies along the tool's y, so turning the hand over about its
    own axis (`flipped`) turns the cup over.
    """
    y = np.array([0.0, 0.0, 1.0 if flipped else -1.0])
    z = np.array([1.0, 0.0, 0.0])
    return pin.SE3(np.column_stack([np.cross(y, z), y, z]), np.array(position))


Observer = Callable[[World], None]


def _idle(_: World) -> None:
    pass


def servo(world: World, target: pin.SE3, observe: Observer = _idle, *, speed: float = 0.2) -> None:
    """Move the tool in a straight line to `target` by resolved-rate control, then stop."""
    model = world.model
    for _ in range(int(30.0 * world.rate_hz)):
        q = world.state().q
        pose = model.forward(q)
        dp = target.translation - pose.translation
        dr = pin.log3(target.rotation @ pose.rotation.T)
        if np.linalg.norm(dp) < 5e-4 and np.linalg.norm(dr) < 5e-3:
            break
        twist = np.concatenate([_clip(4.0 * dp, speed), _clip(4.0 * dr, 0.6)])
        world.set_joint_velocity(model.twist_to_joint_velocity(q, twist, world.period))
        world.step()
        observe(world)
    else:
        raise AssertionError(f"the tool did not reach {target.translation}")
    world.set_joint_velocity(np.zeros(model.dof))


def turn_hand(world: World, angle: float, observe: Observer = _idle) -> None:
    """Turn the last joint by `angle` (rad): the hand rolls about its own axis."""
    target = world.state().q[6] + angle
    while abs(error := target - world.state().q[6]) > 1e-3:
        dq = np.zeros(world.model.dof)
        dq[6] = np.clip(4.0 * error, -0.8, 0.8)
        world.set_joint_velocity(dq)
        world.step()
        observe(world)
    world.set_joint_velocity(np.zeros(world.model.dof))


def grip(world: World, rate: float, observe: Observer = _idle, seconds: float = 0.6) -> None:
    """Close (rate < 0) or open the gripper at `rate` per second for `seconds`."""
    world.set_gripper_velocity(rate)
    for _ in range(int(seconds * world.rate_hz)):
        world.step()
        observe(world)
    world.set_gripper_velocity(0.0)


def _clip(v: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    return v if norm <= limit else v * (limit / norm)


def monitored(task: AdlTask) -> Observer:
    """An observer that feeds the task every world state."""

    def observe(world: World) -> None:
        task.update(world.state())

    return observe


def pick_up(world: World, observe: Observer = _idle) -> None:
    """Enter the upper level, close around the cup, lift it and take it out."""
    servo(world, hand((0.40, CUP[1], CUP[2])), observe)
    servo(world, hand(CUP), observe)
    grip(world, -2.0, observe)
    servo(world, hand((CUP[0], CUP[1], CUP[2] + 0.04)), observe)
    servo(world, hand(OUTSIDE), observe)


def put_away(world: World, observe: Observer = _idle) -> None:
    """Turn the cup right side up and carry it into the lower-left compartment."""
    turn_hand(world, np.pi, observe)
    servo(world, hand((0.45, PLACE[1], PLACE[2] + 0.02), flipped=True), observe)
    servo(world, hand(PLACE, flipped=True), observe)


# -- the scene --------------------------------------------------------------------------------


def test_scene_loads_with_the_cup_and_the_target_region(scene: Scene) -> None:
    assert scene.name == "adl-shelf"
    (cup,) = scene.graspable()
    assert cup.name == "cup" and cup.collide
    assert tilt_deg(cup.placement()) == pytest.approx(180.0)  # upside down
    upper, lower_left = scene.region("upper"), scene.region("lower_left")
    assert upper.contains(cup.placement().translation)
    assert lower_left.contains(PLACE) and not lower_left.contains(CUP)
    assert not scene.region("lower_right").contains(PLACE)


def test_regions_and_graspable_are_validated() -> None:
    region = Region(
        name="r", position=(1.0, 0.0, 0.0), rpy=(0.0, 0.0, np.pi / 2), size=(0.2, 0.4, 0.2)
    )
    assert region.contains((1.0, 0.09, 0.0)) and not region.contains((1.0, 0.11, 0.0))
    with pytest.raises(ConfigurationError, match=r"regions\[0\] \('r'\)\.size"):
        Scene.from_dict({"regions": [{"name": "r", "size": [1, -1, 1]}]})
    with pytest.raises(ConfigurationError, match="cannot be graspable"):
        Scene.from_dict({"objects": [{"name": "p", "shape": "plane", "graspable": True}]})
    with pytest.raises(ConfigurationError, match="two regions are named 'r'"):
        Scene.from_dict({"regions": [{"name": "r", "size": [1, 1, 1]}] * 2})


def test_start_pose_is_in_front_of_the_shelf_and_clear(model: KinematicModel, scene: Scene) -> None:
    tool = model.forward(Q0)
    assert tool.translation == pytest.approx([0.24, -0.01, 0.645], abs=0.01)
    assert tool.rotation[:, 2] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)  # into the shelf
    checker = CollisionChecker(model, scene)
    checker.update(Q0)
    assert checker.in_contact() == frozenset()
    assert checker.min_distance() > 0.05


# -- grasping by attachment -------------------------------------------------------------------


def test_closing_around_the_cup_attaches_it_and_it_moves_with_the_tool(
    model: KinematicModel, scene: Scene
) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    servo(world, hand((0.40, CUP[1], CUP[2])))
    servo(world, hand(CUP))
    state = world.state()
    assert state.held is None and state.in_contact == frozenset()  # fingers may touch the cup
    grip(world, -2.0)
    state = world.state()
    assert state.held == "cup" and state.grasps == 1 and state.gripper == 0.0
    in_hand = model.forward(state.q).actInv(state.objects["cup"])
    servo(world, hand((CUP[0], CUP[1], CUP[2] + 0.04)))
    servo(world, hand(OUTSIDE))
    state = world.state()
    assert state.objects["cup"].translation == pytest.approx(OUTSIDE, abs=2e-3)
    tool = model.forward(state.q)
    assert np.allclose((tool * in_hand).homogeneous, state.objects["cup"].homogeneous)
    assert state.collision_events == 0


def test_a_closed_hand_does_not_pick_up_and_a_far_cup_is_not_grasped(scene: Scene) -> None:
    grasp = Grasp(scene, GraspConfig())
    cup = scene.get("cup").placement()
    beside = hand((CUP[0], CUP[1] + 0.03, CUP[2]))  # 3 cm off the axis
    assert grasp.update(beside, 1.0) is None and grasp.update(beside, 0.0) is None
    assert grasp.held is None
    grasp.update(hand(CUP), 0.0)  # slid onto the cup already closed
    assert grasp.held is None
    assert grasp.update(hand(CUP), 1.0) is None
    assert grasp.update(hand(CUP), 0.4) is GraspEvent.ATTACHED
    assert grasp.update(hand(CUP), 0.55) is None  # between the thresholds: still held
    assert grasp.update(hand(CUP), 0.7) is GraspEvent.RELEASED
    rest = grasp.poses["cup"]
    assert rest.translation[2] == pytest.approx(cup.translation[2] - 0.001, abs=3e-4)


# -- the task ---------------------------------------------------------------------------------


def test_flip_and_place_in_the_lower_left_compartment_succeeds(
    model: KinematicModel, scene: Scene
) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    task = AdlTask(scene)
    observe = monitored(task)
    observe(world)
    pick_up(world, observe)
    put_away(world, observe)
    assert world.state().objects["cup"].rotation[2, 2] > 0.99  # right side up, in the hand
    assert not task.finished
    grip(world, 2.0, observe)
    result = task.result()
    assert result.outcome is Outcome.SUCCESS, result.reason
    assert result.tilt_deg < 5.0 and result.grasps == 1
    assert result.position[2] == pytest.approx(0.20 + 0.06 + 0.001, abs=5e-4)  # settled
    assert result.collisions == {} and result.contact_time == {}
    assert 10.0 < result.elapsed < 60.0
    assert task.annotations()["outcome"] == "success"


def test_release_outside_the_compartment_is_a_drop(model: KinematicModel, scene: Scene) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    task = AdlTask(scene)
    observe = monitored(task)
    observe(world)
    pick_up(world, observe)
    grip(world, 2.0, observe)
    result = task.result()
    assert result.outcome is Outcome.DROPPED and "outside 'lower_left'" in result.reason
    assert result.position[2] == pytest.approx(0.06 + 0.001, abs=5e-4)  # fell onto the table
    assert result.tilt_deg == pytest.approx(180.0)
    task.update(world.state())
    assert task.result() is result  # over for good


def test_driving_the_hand_into_a_board_counts_one_timed_collision(
    model: KinematicModel, scene: Scene
) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    task = AdlTask(scene)
    touching: list[float] = []  # every step at which something touched, seen from outside

    def observe(world: World) -> None:
        state = world.state()
        task.update(state)
        if state.in_contact:
            touching.append(state.t)

    observe(world)
    servo(world, hand((0.40, 0.0, 0.51)), observe)
    assert not touching
    servo(world, hand((0.52, 0.0, 0.51)), observe, speed=0.05)  # into the middle board
    assert {obj for _, obj in world.state().in_contact} == {"shelf_middle"}
    hold = 1.0
    for _ in range(int(hold * RATE)):
        world.step()
        observe(world)
    servo(world, hand((0.40, 0.0, 0.51)), observe, speed=0.05)
    assert not world.state().in_contact
    result = task.result()
    assert result.collisions == {"shelf_middle": 1}
    seen = touching[-1] - touching[0] + world.period  # one unbroken contact
    assert len(touching) == pytest.approx(seen * RATE)
    assert result.contact_time["shelf_middle"] == pytest.approx(seen, abs=1e-6)
    assert result.contact_time["shelf_middle"] > hold
    assert result.outcome is Outcome.RUNNING
    assert all(obj == "shelf_middle" for _, obj in world.collision_counts())


def test_a_held_cup_hitting_the_shelf_counts_as_a_collision(
    model: KinematicModel, scene: Scene
) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    pick_up(world)
    servo(world, hand((0.50, 0.0, 0.56)))  # the cup's rim onto the middle board's edge
    assert ("cup", "shelf_middle") in world.state().in_contact
    assert world.state().object_collisions == {"shelf_middle": 1}
    distances = world.checker.distances()
    assert all(d == np.inf for (_, obj), d in distances.items() if obj == "cup")  # in the hand
    grip(world, 2.0)  # let go: the arm's pairs with the cup count again, the cup's own do not
    distances = world.checker.distances()
    assert np.isfinite(distances[("j2s7s300_link_6_0", "cup")])
    assert distances[("cup", "shelf_top")] == np.inf


def test_a_cup_released_upside_down_or_from_high_up_is_not_a_success(
    model: KinematicModel, scene: Scene
) -> None:
    start = World(model, scene, rate_hz=RATE, q0=Q0).state()
    upside_down = pin.SE3(scene.get("cup").placement().rotation, np.array(PLACE))
    upright = pin.SE3(np.eye(3), np.array(PLACE))
    for carried_at, rest, outcome in [
        (PLACE, upside_down, Outcome.MISPLACED),
        ((PLACE[0], PLACE[1], PLACE[2] + 0.2), upright, Outcome.DROPPED),
        (PLACE, upright, Outcome.SUCCESS),
    ]:
        task = AdlTask(scene)
        task.update(start)
        carried = pin.SE3(rest.rotation, np.array(carried_at))
        task.update(replace(start, t=1.0, held="cup", grasps=1, objects={"cup": carried}))
        result = task.update(replace(start, t=2.0, grasps=1, releases=1, objects={"cup": rest}))
        assert result.outcome is outcome, result.reason
        assert result.elapsed == 2.0 and result.grasps == 1


def test_the_seven_minute_limit_times_out(model: KinematicModel, scene: Scene) -> None:
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    task = AdlTask(scene)
    task.update(world.state())
    for _ in range(419):
        world.step(1.0)
        assert not task.update(world.state()).finished
    world.step(1.0)
    result = task.update(world.state())
    assert result.outcome is Outcome.TIMEOUT and result.elapsed == 420.0
    assert not result.success


def test_the_task_needs_its_cup_and_region(scene: Scene) -> None:
    with pytest.raises(ConfigurationError, match=r"no region 'attic'.*lower_left"):
        AdlTask(scene, target="attic")
    with pytest.raises(ConfigurationError, match="no graspable object 'shelf_top'"):
        AdlTask(scene, obj="shelf_top")


# -- as a pipeline simulator ------------------------------------------------------------------


def test_adl_task_simulator_watches_a_running_world() -> None:
    assert registry.load("sim", "adl-task") is AdlTaskSim
    context = SimContext()
    world_sim = WorldSim(
        WorldSimConfig(arm="kinova-j2s7s300", scene="adl-shelf", rate_hz=200.0, q0=list(Q0)),
        context,
        "world",
    )
    adl = AdlTaskSim(AdlTaskConfig(time_limit=0.3, rate_hz=50.0), context, "adl")
    world_sim.start()
    context.add("world", world_sim)
    try:
        adl.start()
        assert adl.annotations()["outcome"] == "running"
        deadline = time.monotonic() + 5.0
        while not adl.finished and time.monotonic() < deadline:
            time.sleep(0.02)
        adl.check()
        assert adl.result().outcome is Outcome.TIMEOUT
        assert adl.annotations()["outcome"] == "timeout"
        assert "lower_left" in adl.describe()
    finally:
        adl.stop()
        world_sim.stop()
