"""`sip-puff-adl-user`: a simulated sip/puff user doing the ADL shelf task, as a simulator.

The same person as `sip-puff-user` (a `SipPuffOperator` of some severity, timing
calibrated from their own release lag), but what they aim for comes from `AdlPolicy`:
the task's subtasks, planned from the world's scene. `AdlPerson` is the person alone,
one 1/120 s step from what they see, so tests can close the loop in simulated time;
`SipPuffAdlUser` puts them in a pipeline as the Breeze emulator's `PressureSource`.
"""

from __future__ import annotations

import threading
from typing import Annotated, Any

from pydantic import Field

from assistio import devices
from assistio.filters.modal_control import DISPLAY_KEY
from assistio.filters.threshold_map import Thresholds
from assistio.kinematics import KinematicModel
from assistio.messages import SipPuff
from assistio.plugin import PluginConfig
from assistio.scene import Scene
from assistio.sim import SimContext, Simulator
from assistio_sims.adl import AdlTaskSim
from assistio_sims.operators.adl_policy import (
    AdlPolicy,
    Observation,
    PlanSettings,
    SubtaskRecord,
    plan,
)
from assistio_sims.operators.collection_user import person
from assistio_sims.operators.modal_policy import PolicySettings
from assistio_sims.operators.sip_puff import Severity, SipPuffOperator
from assistio_sims.operators.sip_puff_user import release_time_s
from assistio_sims.world import World, WorldSim, WorldState

NonNegative = Annotated[float, Field(ge=0)]


class AdlPerson:
    """Policy and breath together: world state and mode display in, pressure out."""

    def __init__(
        self,
        scene: Scene,
        model: KinematicModel,
        *,
        severity: Severity | str = Severity.ABLE_BODIED,
        seed: int = 0,
        obj: str = "cup",
        target: str = "lower_left",
        reaction_s: float = 0.3,
        anticipation_s: float | None = None,
        grasp_attempts: int = 3,
        plan_settings: PlanSettings | None = None,
        device: str = "breeze",
    ) -> None:
        self.model = model
        self.obj = obj
        self.full_scale_pa = float(devices.load(device).protocol["full_scale_pa"])
        zero = Thresholds.from_device(device).zero
        # The same person whose collection session trained their interface-aware model.
        profile = person(severity, seed)
        self.operator = SipPuffOperator(profile, seed, full_scale_pa=self.full_scale_pa)
        if anticipation_s is None:  # they know their own lag from practice
            anticipation_s = release_time_s(profile, seed, zero)
        timing = PolicySettings(reaction_s=reaction_s, anticipation_s=anticipation_s)
        steps = plan(scene, obj=obj, target=target, settings=plan_settings)
        self.policy = AdlPolicy(steps, timing, grasp_attempts=grasp_attempts)
        self.intent = SipPuff.NULL
        self._was_held = False

    def step(self, t: float, display: tuple[str, int] | None, state: WorldState) -> float:
        """One sample of normalised pressure (sip positive) for what the person sees at `t`."""
        held = state.held == self.obj
        if self._was_held and not held and not self._releasing:
            self.policy.abandon(t, "the cup fell out of the hand")
        self._was_held = held
        if display is None or self.policy.done:
            self.intent = SipPuff.NULL  # the screen is dark, or they are done
        else:
            pose = self.model.forward(state.q)
            seen = Observation(
                display,
                pose.translation,
                pose.rotation,
                state.gripper,
                held,
                self.operator.busy,
            )
            self.intent = self.policy.step(t, seen)
        return self.operator.step(self.intent)

    def end(self, t: float, outcome: str, state: WorldState) -> None:
        """The trial was judged: stop; a release under way is done once the cup is out."""
        released = self._releasing and state.held != self.obj
        self.policy.abandon(t, f"the trial ended: {outcome}", reached=released)

    @property
    def _releasing(self) -> bool:
        step = self.policy.current
        return step is not None and step.opening is not None and step.opening > 0.5


class SipPuffAdlUserConfig(PluginConfig):
    severity: Severity = Severity.ABLE_BODIED
    seed: int = 0
    #: The `[sim]` table of the world whose arm and scene the person watches.
    world: str = "world"
    #: The `[sim]` table of the `adl-task` monitor: the person stops once it has judged.
    task: str | None = "adl"
    object: str = "cup"
    target: str = "lower_left"
    reaction_s: NonNegative = 0.3
    #: How early they let go of a soft action; default: their own measured release time.
    anticipation_s: NonNegative | None = None
    grasp_attempts: Annotated[int, Field(ge=1)] = 3
    approach_clearance: Annotated[float, Field(gt=0)] = 0.10
    withdraw_clearance: Annotated[float, Field(gt=0)] = 0.20
    lift: Annotated[float, Field(gt=0)] = 0.04
    #: The interface's device description: full-scale pressure and thresholds.
    device: str = "breeze"


class SipPuffAdlUser(Simulator):
    """A `PressureSource` for the Breeze emulator; list it after the world and the task."""

    Config = SipPuffAdlUserConfig

    def runs_on_simulated_clock(self) -> bool:
        return True

    def __init__(self, config: PluginConfig, context: SimContext, name: str) -> None:
        super().__init__(config, context, name)
        if not isinstance(config, SipPuffAdlUserConfig):
            raise TypeError(f"SipPuffAdlUser needs a SipPuffAdlUserConfig, got {config!r}")
        self.settings = config
        self._lock = threading.Lock()
        self._world: World | None = None
        self._task: AdlTaskSim | None = None
        self.person: AdlPerson | None = None
        self._error: BaseException | None = None

    # Simulator ---------------------------------------------------------------------------
    def start(self) -> None:
        cfg = self.settings
        world = self.context.require(cfg.world, WorldSim, wanted_by=f"[sim.{self.name}] world",
                                     what="a world")  # fmt: skip
        self._task = None
        if cfg.task:
            where = f"[sim.{self.name}] task"
            self._task = self.context.require(cfg.task, AdlTaskSim, wanted_by=where,
                                              what="an adl-task")  # fmt: skip
        self._world = world.world
        # The world's model belongs to its thread; the person gets their own.
        model = KinematicModel.from_device(world.settings.arm)
        with self._lock:
            self.person = AdlPerson(
                self._world.scene,
                model,
                severity=cfg.severity,
                seed=cfg.seed,
                obj=cfg.object,
                target=cfg.target,
                reaction_s=cfg.reaction_s,
                anticipation_s=cfg.anticipation_s,
                grasp_attempts=cfg.grasp_attempts,
                plan_settings=PlanSettings(
                    approach_clearance=cfg.approach_clearance,
                    withdraw_clearance=cfg.withdraw_clearance,
                    lift=cfg.lift,
                ),
                device=cfg.device,
            )

    def stop(self) -> None:
        """Nothing runs on its own: the emulator's thread drives the person."""

    def check(self) -> None:
        if self._error is not None:
            raise self._error

    def describe(self) -> str:
        cfg = self.settings
        return (
            f"{self.name}: {cfg.severity} sip/puff user (seed {cfg.seed}) doing the ADL task "
            f"({cfg.object!r} to {cfg.target!r}) on [sim.{cfg.world}]"
        )

    def annotations(self) -> dict[str, Any]:
        with self._lock:
            if self.person is None:
                return {}
            return {
                **self.person.policy.summary(),
                "intent": str(self.person.intent),
                "label": str(self.person.operator.label),
            }

    # Results -----------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        """Every subtask done, or the person gave up: the run can end."""
        with self._lock:
            return self.person is not None and self.person.policy.done

    def results(self) -> list[SubtaskRecord]:
        with self._lock:
            return [] if self.person is None else list(self.person.policy.records)

    def switches(self) -> tuple[int, int]:
        """Mode switches so far: (intended, unintended)."""
        with self._lock:
            if self.person is None:
                return 0, 0
            policy = self.person.policy
            return policy.intended_switches, policy.unintended_switches

    # The person --------------------------------------------------------------------------
    def next_pressure_pa(self, t: float) -> float:
        """One 1/120 s sample of breath (Pa, sip positive), called by the emulator thread."""
        try:
            with self._lock:
                assert self.person is not None and self._world is not None, "not started"
                state = self._world.state()
                if self._task is not None and self._task.finished and not self.person.policy.done:
                    self.person.end(t, self._task.result().outcome.value, state)
                display = self.context.display.get(DISPLAY_KEY)
                pressure = self.person.step(t, display, state)
                return pressure * self.person.full_scale_pa
        except Exception as exc:  # the emulator's thread ends; check() tells the runner
            self._error = exc
            raise
