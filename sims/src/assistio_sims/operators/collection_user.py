"""A simulated person doing the data collection task, through the task's own state machine.

Each 1/120 s the person looks at the task's screen (`TaskView`), intends the prompted
action and breathes it with `SipPuffOperator`, so the recorded pressure carries the
operation characteristics of their severity. The label (`intended`) is the operator's
ground truth, not the prompt: it changes when the person starts acting on a prompt,
after their reaction time, and a hard prompt's label covers the pulse they blow, not
the wait before it or the release after it (see `sip_puff`). The prompts themselves,
with their timing, are kept in the file's metadata (`Recorder.prompts`). A hard prompt
that did not clear (a wrong-way or weak pulse) is tried again after a moment at rest,
as a person would.

The pressure is quantised to the Breeze's 8-bit counts: what the driver would report,
without running the HID emulator in real time, so a 7-minute session takes seconds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from assistio import devices
from assistio.collection import CollectionTask, Recorder, Stage, TaskSettings, TaskView
from assistio.collection.schedule import HARD
from assistio.filters.threshold_map import Thresholds
from assistio.messages import SipPuff
from assistio.usermodel.dataset import Collection, default_meta, save_collection
from assistio_sims.operators.sip_puff import PROFILES, Severity, SipPuffOperator, SipPuffProfile

#: How much people of one severity differ from each other (relative spread).
_PERSON_SPREAD = 0.15
_PERSONAL = ("reaction_s", "lag_s_per_unit", "slew_per_s", "soft_level", "hard_level",
             "pulse_hold_s", "wander_std", "lapse_per_s")  # fmt: skip


def person(severity: Severity | str, seed: int) -> SipPuffProfile:
    """The profile of one simulated person: their severity's, varied by their seed.

    Sessions of one person share it; the session seed only changes the moment-to-moment
    randomness, so "trained on one session, tested on another" means the same person.
    """
    base = PROFILES[Severity(severity)]
    rng = np.random.default_rng([seed, 7919])
    factors = np.clip(1.0 + _PERSON_SPREAD * rng.standard_normal(len(_PERSONAL)), 0.7, 1.3)
    changes = {k: getattr(base, k) * float(f) for k, f in zip(_PERSONAL, factors, strict=True)}
    return dataclasses.replace(base, **changes)


def session_seed(seed: int, session: int) -> int:
    """The randomness of one session of a person (operator and prompt schedule)."""
    return int(np.random.SeedSequence([seed, session]).generate_state(1)[0])


class CollectionUser:
    """Intends what the screen prompts; `step` returns the breath of one sample."""

    def __init__(self, profile: SipPuffProfile | Severity | str, seed: int = 0,
                 *, retry_s: float = 0.4) -> None:  # fmt: skip
        self.operator = SipPuffOperator(profile, seed)
        self.retry_s = retry_s
        self._prompt: tuple[int, int, int] | None = None
        self._was_busy = False
        self._rest_until = -1.0

    @property
    def label(self) -> SipPuff:
        """The ground truth of the last sample: the action the person is acting on."""
        return self.operator.label

    def intent(self, view: TaskView) -> SipPuff:
        """What the person means to do, given what the screen shows."""
        if view.stage is not Stage.PROMPT or view.prompts is None or view.active is None:
            self._prompt = None
            return SipPuff.NULL
        action = view.prompts[view.active]
        key = (int(view.phase), view.set_number, view.active)
        if key != self._prompt:
            self._prompt, self._was_busy, self._rest_until = key, False, -1.0
        if action not in HARD:
            return action
        busy = self.operator.busy
        if self._was_busy and not busy:  # the pulse is over and the prompt still stands
            self._rest_until = view.t + self.retry_s
        self._was_busy = busy
        return SipPuff.NULL if view.t < self._rest_until else action

    def step(self, view: TaskView) -> float:
        return self.operator.step(self.intent(view))


def quantiser(device: str = "breeze") -> float:
    """Counts per unit of normalised pressure of the device's report."""
    return float(devices.load(device).protocol["full_scale_count"])


def collect(
    severity: Severity | str,
    seed: int,
    *,
    session: int = 0,
    settings: TaskSettings | None = None,
) -> tuple[Recorder, CollectionTask]:
    """Run one simulated session in accelerated time; the recorder holds its samples."""
    settings = settings or TaskSettings(familiarisation_s=30.0)
    run_seed = session_seed(seed, session)
    task = CollectionTask(settings, seed=run_seed, thresholds=Thresholds.from_device("breeze"))
    user = CollectionUser(person(severity, seed), run_seed)
    recorder = Recorder()
    counts = quantiser()
    dt = 1.0 / settings.rate_hz
    k = 0
    while not task.done:
        t = k * dt
        pressure = round(user.step(task.view) * counts) / counts
        tick = task.step(t, pressure)
        recorder.add(t, pressure, tick, user.label)
        k += 1
    return recorder, task


def meta(
    severity: Severity | str, seed: int, session: int, settings: TaskSettings
) -> dict[str, Any]:
    """The `meta` of a simulated collection file."""
    return default_meta(
        source="simulated", severity=str(Severity(severity)), seed=seed, session=session,
        sets=settings.sets, rate_hz=int(settings.rate_hz),
    )  # fmt: skip


def simulated_session(
    severity: Severity | str,
    seed: int,
    session: int = 0,
    settings: TaskSettings | None = None,
) -> Collection:
    """One simulated session of one person as a `Collection`."""
    settings = settings or TaskSettings(familiarisation_s=30.0)
    recorder, _ = collect(severity, seed, session=session, settings=settings)
    return recorder.collection(meta(severity, seed, session, settings))


def save_session(
    path: str | Path,
    severity: Severity | str,
    seed: int,
    *,
    session: int = 0,
    settings: TaskSettings | None = None,
) -> Path:
    """Simulate one session and write its collection file."""
    return save_collection(path, simulated_session(severity, seed, session, settings))
