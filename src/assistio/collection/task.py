"""The collection task as a state machine driven by pressure samples and their times.

Nothing here reads a clock or a terminal: `step(t, pressure)` advances the task by one
sample and says what that sample was recorded under, and `view` is what the screen
shows. The real session, the terminal UI, the simulated user and the tests all drive
this one class, so the person on screen and the simulated one do the same task.

Completion follows the paper: a soft (or null) prompt needs its pressure held, as the
standard threshold map measures it, for a set time while the dot crosses the channel
to the next prompt; a hard prompt completes the moment the map sees it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, StrEnum

from assistio.collection.schedule import HARD, PromptSet, TaskSettings, practice, schedule
from assistio.filters.threshold_map import Thresholds, classify
from assistio.messages import SipPuff


class Phase(IntEnum):
    """The `phase` column of the collection file."""

    FAMILIARISATION = 0
    COLLECTION = 1
    REST = 2  # breaks and the hand-over from practice to collection


class Stage(StrEnum):
    """Where the task is inside a phase."""

    COUNTDOWN = "countdown"  # the set is shown, get ready
    PROMPT = "prompt"  # one prompt is active
    GAP = "gap"  # back to rest after a prompt
    BREAK = "break"
    HANDOVER = "handover"  # practice is over, feedback goes away
    DONE = "done"


@dataclass(frozen=True, slots=True)
class Tick:
    """What one sample is recorded under: phase, prompt index (or -1), prompted action."""

    phase: Phase
    prompt: int
    shown: SipPuff


@dataclass(frozen=True, slots=True)
class PromptResult:
    """One prompt as it went: `completed` False when its countdown ran out."""

    index: int
    phase: Phase
    action: SipPuff
    start: float
    end: float
    completed: bool


@dataclass(frozen=True, slots=True)
class TaskView:
    """Everything the screen shows at one moment."""

    t: float
    phase: Phase
    stage: Stage
    set_number: int  # 1-based within the phase
    set_count: int  # sets in the phase (practice: the sets shown so far)
    prompts: PromptSet | None
    active: int | None  # index of the active prompt in the set
    completed: tuple[bool | None, ...]  # per prompt of the set: done, missed (False), pending
    dot: float  # 0..3: the progress dot, at prompt k plus the fraction held
    remaining_s: float  # the countdown of the current stage
    feedback: float | None  # raw pressure, shown in familiarisation only
    measured: SipPuff  # the standard map of the last sample

    @property
    def done(self) -> bool:
        return self.stage is Stage.DONE


class CollectionTask:
    """Familiarisation (optional), then the scheduled sets with breaks; see module doc."""

    def __init__(
        self,
        settings: TaskSettings | None = None,
        *,
        seed: int = 0,
        thresholds: Thresholds | None = None,
    ) -> None:
        self.settings = settings or TaskSettings()
        self.thresholds = thresholds or Thresholds.from_device("breeze")
        self.sets = schedule(seed, self.settings.sets)
        self._practice = practice(seed)
        self.results: list[PromptResult] = []
        self._phase = (
            Phase.FAMILIARISATION if self.settings.familiarisation_s > 0 else Phase.COLLECTION
        )
        self._phase_start: float | None = None
        self._set = 0  # index within the phase
        self._stage = Stage.COUNTDOWN
        self._ends = 0.0  # when the current stage's countdown runs out
        self._active = 0
        self._held = 0.0  # seconds in the prompted band during the active prompt
        self._dot = 0.0
        self._outcome: list[bool | None] = [None] * 3
        self._prompt_start = 0.0
        self._prompt_index = -1  # running index over every prompt shown
        self._last_t: float | None = None
        self._pressure = 0.0
        self._measured = SipPuff.NULL

    # Driving ------------------------------------------------------------------------------
    def step(self, t: float, pressure: float) -> Tick:
        """Advance to time `t` with one pressure sample; returns what it is recorded under."""
        if self._last_t is None:
            self._last_t = t
            self._begin(Stage.COUNTDOWN, t)
        dt = max(0.0, min(t - self._last_t, 2.0 / self.settings.rate_hz))
        self._last_t = t
        self._expire(t)
        tick = self._tick()
        self._pressure = pressure
        self._measured = classify(pressure, self.thresholds)
        if self._stage is Stage.PROMPT:
            self._progress(t, dt)
        return tick

    @property
    def done(self) -> bool:
        return self._stage is Stage.DONE

    @property
    def view(self) -> TaskView:
        familiar = self._phase is Phase.FAMILIARISATION and self._stage is not Stage.HANDOVER
        showing = self._stage in (Stage.COUNTDOWN, Stage.PROMPT, Stage.GAP)
        t = self._last_t or 0.0
        return TaskView(
            t=t,
            phase=self._phase_of_stage(),
            stage=self._stage,
            set_number=self._set + 1,
            set_count=self.settings.sets if self._phase is Phase.COLLECTION else self._set + 1,
            prompts=self._current_set() if showing else None,
            active=self._active if self._stage is Stage.PROMPT else None,
            completed=tuple(self._outcome),
            dot=self._dot,
            remaining_s=max(0.0, self._ends - t),
            feedback=self._pressure if familiar else None,
            measured=self._measured,
        )

    # Stages -------------------------------------------------------------------------------
    def _current_set(self) -> PromptSet:
        if self._phase is Phase.COLLECTION:
            return self.sets[self._set]
        return self._practice[self._set % len(self._practice)]

    def _phase_of_stage(self) -> Phase:
        return Phase.REST if self._stage in (Stage.BREAK, Stage.HANDOVER) else self._phase

    def _tick(self) -> Tick:
        if self._stage is Stage.PROMPT:
            action = self._current_set()[self._active]
            return Tick(self._phase_of_stage(), self._prompt_index, action)
        return Tick(self._phase_of_stage(), -1, SipPuff.NULL)

    def _begin(self, stage: Stage, t: float) -> None:
        s = self.settings
        self._stage = stage
        if stage is Stage.COUNTDOWN:
            if self._phase_start is None:
                self._phase_start = t
            self._active, self._dot, self._outcome = 0, 0.0, [None] * 3
            self._ends = t + s.set_countdown_s
        elif stage is Stage.PROMPT:
            self._held = 0.0
            self._prompt_start = t
            self._prompt_index += 1
            self._ends = t + s.prompt_timeout_s
        elif stage is Stage.GAP:
            self._ends = t + s.gap_s
        elif stage is Stage.BREAK:
            self._ends = t + s.break_s
        elif stage is Stage.HANDOVER:
            self._ends = t + max(s.set_countdown_s, s.gap_s)

    def _expire(self, t: float) -> None:
        """Run out every countdown due by `t` (several if a stage lasts zero seconds)."""
        while self._stage is not Stage.DONE and t >= self._ends:
            stage = self._stage
            if stage is Stage.COUNTDOWN:
                self._begin(Stage.PROMPT, self._ends)
            elif stage is Stage.PROMPT:
                self._finish_prompt(self._ends, completed=False)
            elif stage is Stage.GAP:
                self._next_prompt(self._ends)
            elif stage is Stage.BREAK:
                self._begin(Stage.COUNTDOWN, self._ends)
            elif stage is Stage.HANDOVER:
                self._phase, self._set, self._phase_start = Phase.COLLECTION, 0, None
                self._begin(Stage.COUNTDOWN, self._ends)

    def _progress(self, t: float, dt: float) -> None:
        action = self._current_set()[self._active]
        if action in HARD:
            if self._measured == action:
                self._finish_prompt(t, completed=True)
            return
        if self._measured == action:
            self._held += dt
        s = self.settings
        hold = s.null_hold_s if action == SipPuff.NULL else s.soft_hold_s
        fraction = 1.0 if hold <= 0 else min(1.0, self._held / hold)
        self._dot = self._active + fraction
        if fraction >= 1.0:
            self._finish_prompt(t, completed=True)

    def _finish_prompt(self, t: float, *, completed: bool) -> None:
        action = self._current_set()[self._active]
        self.results.append(
            PromptResult(self._prompt_index, self._phase, action, self._prompt_start, t, completed)
        )
        self._outcome[self._active] = completed
        self._dot = self._active + 1.0
        self._begin(Stage.GAP, t)

    def _next_prompt(self, t: float) -> None:
        if self._active + 1 < len(self._outcome):
            self._active += 1
            self._begin(Stage.PROMPT, t)
            return
        self._set += 1
        s = self.settings
        assert self._phase_start is not None
        if self._phase is Phase.FAMILIARISATION:
            if t - self._phase_start >= s.familiarisation_s:
                self._begin(Stage.HANDOVER, t)
            else:
                self._begin(Stage.COUNTDOWN, t)
        elif self._set >= s.sets:
            self._stage = Stage.DONE
        elif self._set % s.break_every == 0 and s.break_s > 0:
            self._begin(Stage.BREAK, t)
        else:
            self._begin(Stage.COUNTDOWN, t)
