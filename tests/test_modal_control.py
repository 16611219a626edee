"""`modal-control` on hand-made frames, and the modal task policy of simulated users."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from assistio.filter import PipelineServices, StageContext
from assistio.filters.modal_control import (
    DISPLAY_KEY,
    MODES,
    ModalControl,
    ModalControlConfig,
)
from assistio.filters.threshold_map import Thresholds, classify
from assistio.frame import Frame
from assistio.messages import InterfaceAction, SipPuff
from assistio.sim import SimContext
from assistio_sims.operators.modal_policy import (
    Goal,
    ModalPolicy,
    Phase,
    PolicySettings,
    pose_error,
    shorter_way,
)
from assistio_sims.operators.sip_puff import SipPuffOperator

HP, SP, N, SS, HS = (
    SipPuff.HARD_PUFF,
    SipPuff.SOFT_PUFF,
    SipPuff.NULL,
    SipPuff.SOFT_SIP,
    SipPuff.HARD_SIP,
)
DT = 1.0 / 120.0


class Modal:
    """A `modal-control` filter with a display board, stepped one action per tick."""

    def __init__(self, **options: object) -> None:
        self.context = SimContext()
        self.filter = ModalControl(ModalControlConfig(**options), name="modal-control")
        services = PipelineServices(display=self.context.display)
        self.filter.setup(StageContext(120.0, services=services))
        self.filter.reset()
        self.tick = 0

    def __call__(self, *labels: SipPuff) -> Frame:
        """Step once per label; the last frame."""
        for label in labels:
            t = self.tick * DT
            frame = Frame(t, self.tick, action=InterfaceAction(t, label))
            self.filter.step(frame)
            self.tick += 1
        return frame

    @property
    def mode(self) -> str:
        return self.filter.mode


# -- modal-control ----------------------------------------------------------------------------


def test_hard_puff_goes_round_the_cycle_forward_with_wrap() -> None:
    modal = Modal()
    seen = []
    for _ in MODES:
        modal(HP, N)
        seen.append(modal.mode)
    assert seen == [*MODES[1:], "x"]
    assert modal.filter.switches == len(MODES)


def test_hard_sip_goes_round_the_cycle_backward_with_wrap() -> None:
    modal = Modal(start_mode="y")
    seen = []
    for _ in MODES:
        modal(HS, N)
        seen.append(modal.mode)
    assert seen == ["x", "gripper", "yaw", "pitch", "roll", "z", "y"]


def test_a_held_hard_action_switches_once() -> None:
    modal = Modal()
    modal(*[HP] * 60)
    assert (modal.mode, modal.filter.switches) == ("y", 1)
    modal(*[HS] * 60)  # a new action, held as long: one switch back
    assert (modal.mode, modal.filter.switches) == ("x", 2)
    modal(N, HS, HS, N)
    assert (modal.mode, modal.filter.switches) == ("gripper", 3)


@pytest.mark.parametrize("index", range(6))
def test_soft_actions_move_in_the_current_mode_at_the_configured_speed(index: int) -> None:
    modal = Modal(start_mode=MODES[index], linear_speed=0.07, angular_speed=0.4)
    speed = 0.07 if index < 3 else 0.4
    expected = np.zeros(6)
    for label, sign in ((SP, 1.0), (SS, -1.0), (N, 0.0)):
        frame = modal(label)
        expected[index] = sign * speed
        assert frame.twist is not None and frame.gripper is not None
        np.testing.assert_array_equal(frame.twist.values, expected)
        assert frame.gripper.velocity == 0.0


def test_gripper_mode_opens_and_closes_and_never_moves_the_arm() -> None:
    modal = Modal(start_mode="gripper", gripper_speed=0.8)
    for label, velocity in ((SP, 0.8), (SS, -0.8), (N, 0.0)):
        frame = modal(label)
        assert frame.gripper is not None and frame.gripper.velocity == velocity
        assert frame.twist is not None and not frame.twist.values.any()


def test_latch_starts_and_stops_on_soft_onsets_and_stops_on_a_switch() -> None:
    modal = Modal(paradigm="latch", linear_speed=0.05)

    def vx(*labels: SipPuff) -> float:
        frame = modal(*labels)
        assert frame.twist is not None
        return float(frame.twist.values[0])

    assert vx(SP) == 0.05
    assert vx(N, N, N) == 0.05  # keeps going without pressure
    assert vx(SP, SP) == 0.0  # the next soft onset stops it
    assert vx(N, SS) == -0.05
    assert vx(N, SP) == 0.0  # any soft onset stops, whatever its direction
    assert vx(N, SS, N) == -0.05
    frame = modal(HP)  # a switch stops the motion, and it stays stopped
    assert frame.twist is not None and not frame.twist.values.any()
    assert modal.mode == "y"
    frame = modal(N, N)
    assert frame.twist is not None and not frame.twist.values.any()


def test_momentary_motion_needs_sustained_pressure() -> None:
    modal = Modal()
    assert modal(SP).twist.values[0] > 0  # type: ignore[union-attr]
    assert modal(N).twist.values[0] == 0  # type: ignore[union-attr]


def test_display_board_and_annotations_follow_every_tick() -> None:
    modal = Modal()
    frame = modal(N)
    assert modal.context.display[DISPLAY_KEY] == ("x", 0)
    assert frame.annotations["modal-control"] == {"mode": "x", "switched": False, "direction": 0}
    frame = modal(HP)
    assert modal.context.display[DISPLAY_KEY] == ("y", 1)
    assert frame.annotations["modal-control"]["switched"] is True
    frame = modal(HP)  # still held: no switch
    assert frame.annotations["modal-control"]["switched"] is False
    frame = modal(SS)
    assert frame.annotations["modal-control"] == {"mode": "y", "switched": False, "direction": -1}


def test_without_a_sim_context_there_is_no_board() -> None:
    flt = ModalControl(ModalControlConfig(), name="modal-control")
    flt.setup(StageContext(120.0))
    frame = Frame(0.0, 0, action=InterfaceAction(0.0, HP))
    flt.step(frame)
    assert flt.mode == "y"


def test_reset_returns_to_the_start_mode() -> None:
    modal = Modal(start_mode="z")
    modal(HP, N, HP)
    modal.filter.reset()
    assert (modal.mode, modal.filter.switches) == ("z", 0)


def test_status_lines_show_the_cycle_with_the_current_mode_marked() -> None:
    modal = Modal()
    frame = modal(HS)
    lines = modal.filter.status_lines(frame)
    assert len(lines) == 1 + len(MODES)
    marked = [line for line in lines if "(*)" in line]
    assert len(marked) == 1 and "gripper" in marked[0]
    assert "close" in marked[0] and "open" in marked[0]
    assert [m for m in MODES if any(f" {m} " in line for line in lines[1:])] == list(MODES)
    assert Modal(display=False).filter.status_lines(frame) == []


# -- the task policy --------------------------------------------------------------------------

ORIGIN = np.zeros(3)
UPRIGHT = np.eye(3)
SETTINGS = PolicySettings(
    position_tolerance=0.02, angle_tolerance=0.1, reaction_s=0.2, switch_timeout_s=0.5
)


class Person:
    """A policy fed by hand: display, pose and pulse state per 1/120 s step."""

    def __init__(self, goal: Goal, mode: str = "x") -> None:
        self.policy = ModalPolicy(SETTINGS)
        self.display = (mode, 0)
        self.position, self.rotation = ORIGIN.copy(), UPRIGHT.copy()
        self.t = 0.0
        self.policy.set_goal(goal, self.t)

    def step(self, busy: bool = False) -> SipPuff:
        self.t += DT
        return self.policy.step(self.t, self.display, self.position, self.rotation, busy)

    def until_intent(self, limit_s: float = 3.0) -> list[SipPuff]:
        """Steps until the first intent that is not null (inclusive)."""
        intents = [self.step()]
        while intents[-1] is N and len(intents) < limit_s / DT:
            intents.append(self.step())
        return intents

    def show(self, mode: str) -> None:
        self.display = (mode, self.display[1] + 1)


def goal(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, rpy=(0.0, 0.0, 0.0)) -> Goal:
    return Goal.from_rpy([dx, dy, dz], rpy)


def test_pose_error_is_position_and_base_frame_rotation_vector() -> None:
    target = Goal(np.array([0.1, -0.2, 0.3]), pin.exp3(np.array([0.0, 0.0, 0.4])))
    tilted = pin.exp3(np.array([0.2, 0.0, 0.0]))
    error = pose_error(target, ORIGIN, UPRIGHT)
    np.testing.assert_allclose(error, [0.1, -0.2, 0.3, 0.0, 0.0, 0.4], atol=1e-12)
    # What is left is what a base-frame angular velocity would have to add.
    rest = pose_error(target, ORIGIN, tilted)
    np.testing.assert_allclose(pin.exp3(rest[3:]) @ tilted, target.rotation, atol=1e-12)
    assert not pose_error(Goal(np.zeros(3)), ORIGIN, tilted)[3:].any()  # position only


def test_waits_its_reaction_time_then_moves_in_the_mode_it_is_in() -> None:
    person = Person(goal(dx=0.1))
    intents = person.until_intent()
    assert intents[-1] is SP and len(intents) * DT == pytest.approx(0.2, abs=2 * DT)
    assert person.policy.phase is Phase.MOVE and person.policy.target == "x"
    person2 = Person(goal(dx=-0.1))
    assert person2.until_intent()[-1] is SS


@pytest.mark.parametrize(
    ("target", "mode", "expected"),
    [
        (goal(dx=0.05, rpy=(0, 0, 0.5)), "yaw", SP),  # yaw: 5 tolerances, x: 2.5
        (goal(dz=-0.1, rpy=(0.3, 0, 0)), "z", SS),  # z: 5 tolerances, roll: 3
        (goal(dy=0.03, rpy=(0, -0.4, 0)), "pitch", SS),
    ],
)
def test_picks_the_largest_error_relative_to_its_tolerance(
    target: Goal, mode: str, expected: SipPuff
) -> None:
    person = Person(target, mode)
    assert person.until_intent()[-1] is expected
    assert person.policy.target == mode


@pytest.mark.parametrize(
    ("current", "target", "step"),
    [("x", "z", 1), ("x", "yaw", -1), ("yaw", "x", 1), ("pitch", "x", 1), ("y", "gripper", -1)],
)
def test_shorter_way_round_the_cycle(current: str, target: str, step: int) -> None:
    assert shorter_way(current, target) == step


def test_one_hard_action_per_switch_then_waits_for_the_display() -> None:
    person = Person(goal(rpy=(0, 0, -0.5)))  # yaw, two back from x
    assert person.until_intent()[-1] is HS
    assert person.policy.requested == 1
    # The pulse takes a while: nothing more is asked while it lasts and nothing shows.
    assert all(person.step(busy=True) is N for _ in range(60))
    person.show("gripper")
    intents = person.until_intent()
    assert intents[-1] is HS and len(intents) * DT == pytest.approx(0.2, abs=2 * DT)
    person.show("yaw")
    assert person.until_intent()[-1] is SS  # in yaw now, negative
    assert (person.policy.requested, person.policy.unintended) == (2, 0)


def test_replans_after_an_unintended_switch() -> None:
    person = Person(goal(rpy=(0.5, 0, 0)))  # roll: three forward from x
    assert person.until_intent()[-1] is HP
    person.show("gripper")  # the puff went the wrong way
    # From the gripper, roll is three back: the plan turns round.
    assert person.until_intent()[-1] is HS
    assert (person.policy.requested, person.policy.unintended) == (2, 1)


def test_an_accidental_switch_while_moving_stops_the_motion_and_is_undone() -> None:
    person = Person(goal(dz=0.1), mode="z")
    assert person.until_intent()[-1] is SP
    person.show("roll")
    assert person.step() is N  # lets go at once
    assert person.policy.unintended == 1
    assert person.until_intent()[-1] is HS  # back to z


def test_a_switch_that_never_shows_is_asked_again() -> None:
    person = Person(goal(dy=0.1))
    assert person.until_intent()[-1] is HP
    for _ in range(30):
        person.step(busy=True)
    intents = person.until_intent()  # timeout (0.5 s) after the pulse, then reaction
    assert intents[-1] is HP
    assert len(intents) * DT == pytest.approx(0.7, abs=3 * DT)
    assert (person.policy.requested, person.policy.missed) == (2, 1)


def test_lets_go_early_by_the_observed_speed_times_the_anticipation() -> None:
    settings = PolicySettings(position_tolerance=0.02, anticipation_s=0.3, reaction_s=0.1)
    policy = ModalPolicy(settings)
    policy.set_goal(goal(dx=0.2), 0.0)
    x, t, speed = 0.0, 0.0, 0.05
    intent = N
    while intent is not SP:
        t += DT
        intent = policy.step(t, ("x", 0), np.array([x, 0, 0]), UPRIGHT)
    while intent is SP:
        t += DT
        x += speed * DT
        intent = policy.step(t, ("x", 0), np.array([x, 0, 0]), UPRIGHT)
    # Let go 0.3 s x 0.05 m/s before the aim of half the tolerance.
    assert 0.2 - x == pytest.approx(0.5 * 0.02 + 0.3 * speed, abs=0.002)


def test_done_when_every_dimension_is_within_tolerance() -> None:
    person = Person(goal(dx=0.015, dy=-0.019, rpy=(0.05, -0.09, 0.0)))
    assert all(person.step() is N for _ in range(60))
    assert person.policy.reached and person.policy.phase is Phase.DONE


@pytest.mark.parametrize("severity", ["able-bodied", "moderate"])
def test_policy_and_operator_reach_a_pose_through_the_standard_map(severity: str) -> None:
    """Closed loop in simulated time: person -> threshold map -> modal-control -> tool."""
    thresholds = Thresholds.from_device("breeze")
    operator = SipPuffOperator(severity, seed=1)
    modal = Modal(linear_speed=0.05, angular_speed=0.25)
    policy = ModalPolicy(PolicySettings(anticipation_s=0.4 if severity == "moderate" else 0.25))
    target = goal(dx=0.08, dz=-0.06, rpy=(0.0, 0.0, 0.3))
    policy.set_goal(target, 0.0)
    position, rotation = ORIGIN.copy(), UPRIGHT.copy()
    label = N
    for k in range(round(120 / DT)):
        t = k * DT
        display = modal.context.display.get(DISPLAY_KEY, ("x", 0))
        pressure = operator.step(policy.step(t, display, position, rotation, operator.busy))
        if k % 2 == 0:  # the standard map at 60 Hz
            label = classify(pressure, thresholds)
        frame = modal(label)
        assert frame.twist is not None
        position = position + frame.twist.values[:3] * DT
        rotation = pin.exp3(frame.twist.values[3:] * DT) @ rotation
        if policy.reached:
            break
    assert policy.reached, f"{severity}: not reached in 120 s, {policy.phase}"
    error = pose_error(target, position, rotation)
    assert np.all(np.abs(error) <= SETTINGS.tolerances())
    assert policy.requested >= 3  # x -> z -> yaw at least
