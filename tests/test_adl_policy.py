"""The simulated sip/puff operator doing the ADL shelf task (deliverable 6 of issue 5).

The plan is checked against the scene it comes from; a missed grasp against a toy modal
interface; then the whole person (policy + breath) closes the loop in simulated time
through the standard map, modal control and the kinematic world; finally the shipped
Std-Map pipeline is validated and run briefly on the emulated Jaco.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from assistio import config
from assistio.cli import main as assistio_main
from assistio.filter import PipelineServices, StageContext
from assistio.filters.modal_control import DISPLAY_KEY, MODES, ModalControl, ModalControlConfig
from assistio.filters.threshold_map import ThresholdMap, ThresholdMapConfig
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import InterfaceSample, SipPuff
from assistio.scene import Scene
from assistio.sim import SimContext
from assistio_sims import adl_run, cli
from assistio_sims.adl import AdlResult, AdlTask, Outcome, tilt_deg
from assistio_sims.operators.adl_policy import (
    AdlPolicy,
    Observation,
    PlanSettings,
    Step,
    Subtask,
    plan,
)
from assistio_sims.operators.adl_user import AdlPerson, SipPuffAdlUser
from assistio_sims.operators.modal_policy import PolicySettings
from assistio_sims.world import World

Q0 = np.radians([180.0, 130.0, 180.0, 300.0, 180.0, 200.0, 0.0])
RATE = 120.0
ORDER = [
    Subtask.APPROACH_UPPER,
    Subtask.ENTER_UPPER,
    Subtask.GRASP,
    Subtask.LIFT,
    Subtask.WITHDRAW,
    Subtask.FLIP_HALF,
    Subtask.FLIP,
    Subtask.ACROSS,
    Subtask.APPROACH_LOWER,
    Subtask.ENTER_LOWER,
    Subtask.LOWER,
    Subtask.RELEASE,
    Subtask.RETREAT,
]


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.load("adl-shelf")


@pytest.fixture(scope="module")
def model() -> KinematicModel:
    return KinematicModel.from_device("kinova-j2s7s300")


def by_name(steps: list[Step]) -> dict[Subtask, Step]:
    return {s.subtask: s for s in steps}


# -- the plan -----------------------------------------------------------------------------


def test_the_plan_is_the_coached_subtasks_in_order(scene: Scene) -> None:
    steps = plan(scene)
    assert [s.subtask for s in steps] == ORDER
    grippers = {s.subtask: s.opening for s in steps if s.opening is not None}
    assert grippers == {Subtask.GRASP: 0.0, Subtask.RELEASE: 1.0}  # close, then open
    assert all(s.goal is not None for s in steps if s.opening is None)
    with pytest.raises(ValueError, match="not both"):
        Step(Subtask.GRASP)


def test_goals_come_from_the_cup_and_the_regions(scene: Scene, model: KinematicModel) -> None:
    s = PlanSettings()
    steps = by_name(plan(scene, settings=s))
    cup = scene.get("cup").placement()
    lower = scene.region("lower_left")

    def at(subtask: Subtask) -> np.ndarray:
        goal = steps[subtask].goal
        assert goal is not None
        return goal.position

    assert at(Subtask.ENTER_UPPER) == pytest.approx(cup.translation)  # grasp point = centre
    assert steps[Subtask.ENTER_UPPER].position_tolerance == s.fine_tolerance
    front = 0.65 - 0.30 / 2  # the upper level's open face
    assert at(Subtask.APPROACH_UPPER) == pytest.approx(
        [front - s.approach_clearance, cup.translation[1], cup.translation[2]]
    )
    assert at(Subtask.LIFT) == pytest.approx(cup.translation + np.array([0.0, 0.0, s.lift]))
    assert at(Subtask.WITHDRAW)[0] == pytest.approx(front - s.withdraw_clearance)
    placed = at(Subtask.LOWER)
    assert lower.contains(placed)
    floor = lower.position[2] - lower.size[2] / 2
    assert placed[2] - 0.06 - floor == pytest.approx(s.release_height)  # cup half height 6 cm
    assert placed[:2] == pytest.approx(lower.position[:2])
    assert at(Subtask.ACROSS)[1:] == pytest.approx([lower.position[1], at(Subtask.WITHDRAW)[2]])
    # Carrying keeps the start pose's hand; the flip turns it about its own axis and
    # turns a cup held from the start orientation right side up.
    start = model.forward(Q0).rotation
    carry, flipped = steps[Subtask.LIFT].goal, steps[Subtask.FLIP].goal  # type: ignore[union-attr]
    assert carry is not None and flipped is not None
    assert carry.rotation == pytest.approx(start, abs=1e-6)
    assert flipped.rotation is not None and carry.rotation is not None
    assert flipped.rotation[:, 2] == pytest.approx(carry.rotation[:, 2])
    in_hand = pin.SE3(carry.rotation, cup.translation).actInv(cup)
    assert tilt_deg(cup) == pytest.approx(180.0)
    assert tilt_deg(pin.SE3(flipped.rotation, placed) * in_hand) == pytest.approx(0.0, abs=1e-6)


def test_moving_the_cup_and_the_target_moves_the_goals(scene: Scene) -> None:
    data = scene.model_dump()
    for obj in data["objects"]:
        if obj["name"] == "cup":
            obj["position"] = [0.70, 0.10, 0.582]
    for region in data["regions"]:
        if region["name"] == "lower_left":
            region["position"] = [0.65, 0.14, 0.35]
    moved = by_name(plan(Scene.from_dict(data)))
    enter, lower = moved[Subtask.ENTER_UPPER].goal, moved[Subtask.LOWER].goal
    assert enter is not None and lower is not None
    assert enter.position == pytest.approx([0.70, 0.10, 0.582])
    assert lower.position[:2] == pytest.approx([0.65, 0.14])


# -- a missed grasp -----------------------------------------------------------------------


def toy_grasps(policy: AdlPolicy, held_after: int, seconds: float = 60.0) -> int:
    """Drive `policy` through a perfect modal interface that only moves the gripper.

    The hand holds the cup from the `held_after`-th closing on; returns closings made.
    """
    mode, switches, opening, previous, closings = "z", 0, 1.0, SipPuff.NULL, 0
    dt = 1.0 / RATE
    for tick in range(int(seconds * RATE)):
        if policy.done:
            break
        held = closings >= held_after and opening < 0.5
        seen = Observation((mode, switches), np.zeros(3), np.eye(3), opening, held)
        intent = policy.step(tick * dt, seen)
        if intent != previous and intent in (SipPuff.HARD_PUFF, SipPuff.HARD_SIP):
            step = 1 if intent is SipPuff.HARD_PUFF else -1
            mode, switches = MODES[(MODES.index(mode) + step) % len(MODES)], switches + 1
        if mode == "gripper" and intent in (SipPuff.SOFT_SIP, SipPuff.SOFT_PUFF):
            was_open = opening >= 0.5
            rate = 0.5 if intent is SipPuff.SOFT_PUFF else -0.5
            opening = float(np.clip(opening + rate * dt, 0.0, 1.0))
            closings += was_open and opening < 0.5
        previous = intent
    return closings


def test_a_missed_grasp_is_reopened_and_tried_again() -> None:
    policy = AdlPolicy([Step(Subtask.GRASP, opening=0.0)], PolicySettings(anticipation_s=0.0))
    assert toy_grasps(policy, held_after=2) == 2
    assert policy.done and not policy.stopped
    records = [(r.subtask, r.attempt, r.reached) for r in policy.records]
    assert records == [
        (Subtask.GRASP, 1, False),
        (Subtask.REOPEN, 1, True),
        (Subtask.GRASP, 2, True),
    ]
    assert policy.records[0].intended_switches == 3  # z -> y -> x -> gripper, the short way
    assert policy.records[1].intended_switches == 0  # already in the gripper mode


def test_the_person_gives_up_after_the_allowed_grasps() -> None:
    policy = AdlPolicy(
        [Step(Subtask.GRASP, opening=0.0)], PolicySettings(anticipation_s=0.0), grasp_attempts=2
    )
    toy_grasps(policy, held_after=99)
    assert policy.done and policy.stopped == "grasp missed 2 times"
    assert [r.subtask for r in policy.records] == [Subtask.GRASP, Subtask.REOPEN, Subtask.GRASP]


# -- the closed loop in simulated time ----------------------------------------------------


def closed_loop(
    scene: Scene, model: KinematicModel, severity: str, seed: int = 0, limit: float = 420.0
) -> tuple[AdlResult, AdlPerson]:
    """Person -> standard map (60 Hz) -> modal-control -> resolved rate -> world, at 120 Hz."""
    world = World(model, scene, rate_hz=RATE, q0=Q0)
    task = AdlTask(scene, time_limit=limit)
    person = AdlPerson(scene, KinematicModel.from_device("kinova-j2s7s300"),
                       severity=severity, seed=seed)  # fmt: skip
    sim = SimContext()
    standard_map = ThresholdMap(ThresholdMapConfig(channel=0), name="map")
    modal = ModalControl(ModalControlConfig(linear_speed=0.05, angular_speed=0.3), name="modal")
    modal.setup(StageContext(RATE, services=PipelineServices(display=sim.display)))
    task.update(world.state())
    tick = 0
    while not task.finished:
        t, state = tick / RATE, world.state()
        pressure = person.step(t, sim.display.get(DISPLAY_KEY), state)
        frame = Frame(t=t, tick=tick, sample=InterfaceSample(t, tick, np.array([pressure])))
        standard_map.step(frame)
        modal.step(frame)
        assert frame.twist is not None and frame.gripper is not None
        dq = model.twist_to_joint_velocity(state.q, frame.twist.values, 1.0 / RATE)
        world.set_joint_velocity(dq)
        world.set_gripper_velocity(frame.gripper.velocity)
        world.step()
        task.update(world.state())
        tick += 1
    person.end(tick / RATE, task.result().outcome.value, world.state())
    return task.result(), person


def test_an_able_bodied_user_puts_the_cup_away(scene: Scene, model: KinematicModel) -> None:
    result, person = closed_loop(scene, model, "able-bodied")
    assert result.outcome is Outcome.SUCCESS, result.reason
    assert result.tilt_deg < 20.0 and result.grasps == 1
    assert result.collisions == {}
    assert 30.0 < result.elapsed < 150.0
    policy = person.policy
    done = [r.subtask for r in policy.records if r.reached]
    assert done == ORDER[:-1]  # judged as the gripper opened: no need to back out
    assert policy.intended_switches > 10 and policy.unintended_switches <= 3


# -- the pipeline -------------------------------------------------------------------------


def test_the_std_map_pipeline_checks(capsys: pytest.CaptureFixture[str]) -> None:
    assert assistio_main(["check", str(adl_run.PIPELINE)]) == 0
    assert "ok" in capsys.readouterr().out
    cfg = adl_run.load(severity="moderate", seed=3, time_limit=12.0)
    plugins = {s.table: s.options for s in cfg.sims}
    assert plugins["sim.user"].severity == "moderate" and plugins["sim.user"].seed == 3  # type: ignore[attr-defined]
    assert plugins["sim.adl"].time_limit == 12.0  # type: ignore[attr-defined]
    assert any(issubclass(s.cls, SipPuffAdlUser) for s in config.load(adl_run.PIPELINE).sims)
    args = cli.build_parser().parse_args(["adl", "--severity", "mild", "--time-limit", "5"])
    assert (args.severity, args.time_limit, args.seed) == ("mild", 5.0, None)


def test_a_short_pipeline_run_on_the_jaco_times_out_and_reports() -> None:
    report = adl_run.run(adl_run.load(time_limit=3.0))
    assert report.exit_code == 0, report.run.reason
    assert report.result is not None and report.result.outcome is Outcome.TIMEOUT
    assert report.subtasks and report.subtasks[0].subtask is Subtask.APPROACH_UPPER
    text = adl_run.format_report(report)
    assert "outcome: timeout" in text and "mode switches:" in text
