"""A simulated person breathing into a sip/puff at 120 Hz.

The model reproduces the five operation characteristics of the interface-aware
paper (section III-B), so filters can be tested against realistic errors:

- duration: hard actions are one short pulse, soft actions are held;
- over/undershoot: a held soft pressure wanders around its level and lapses
  towards zero, leaving the soft band more often at higher severity;
- lag: the person reacts after a latency that grows with the pressure change and
  then moves at a limited rate, so bigger changes take longer;
- pass-through: a pulse ramps continuously through the soft band to hard;
- accidental hard: short unintended spikes into hard, at rest and while soft.

Pressure is normalised to [-1, 1], sip positive and puff negative, like the
Breeze driver's `pressure` channel; all randomness comes from one seeded stream.

The ground-truth label (`SipPuffOperator.label`) is what the person is doing, which
changes when they start acting on a new intent, not when it is given: until their
reaction they are, for anyone watching the interface, still doing the previous
action (or resting). A hard action's label covers the pulse they produce, its rise
and hold; on the release they are back to what comes next (null, or a soft action
they have already reacted to), so the fall through the soft band is not labelled
soft. Lapses, overshoot, accidental spikes and wrong-way pulses keep the intended
label: those are the errors the interface-aware map is there to see through.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from assistio.messages import SipPuff

HARD = frozenset({SipPuff.HARD_SIP, SipPuff.HARD_PUFF})
SOFT = frozenset({SipPuff.SOFT_SIP, SipPuff.SOFT_PUFF})
SIGN = {
    SipPuff.HARD_SIP: 1.0,
    SipPuff.SOFT_SIP: 1.0,
    SipPuff.NULL: 0.0,
    SipPuff.SOFT_PUFF: -1.0,
    SipPuff.HARD_PUFF: -1.0,
}
_TREMOR_TAU_S = 0.05  # breath tremor is fast but not white: the signal stays smooth


class Severity(StrEnum):
    """How strongly the operation characteristics show, from none to severe."""

    ABLE_BODIED = "able-bodied"
    MILD = "mild"
    MODERATE = "moderate"
    SEVERE = "severe"


@dataclass(frozen=True)
class SipPuffProfile:
    """Parameters of one simulated person; pressures are normalised magnitudes."""

    #: Latency (s) before the person reacts to a new intent, plus (s per unit of
    #: pressure change) so that larger changes start later (lag).
    reaction_s: float
    lag_s_per_unit: float
    #: Steady movement: rate limit (1/s) and first-order time constant (s).
    slew_per_s: float
    tau_s: float
    #: Sustained soft commands: mean level, spread of the level from hold to hold,
    #: slow wander around it (std, correlation time) (over/undershoot).
    soft_level: float
    level_spread: float
    wander_std: float
    wander_tau_s: float
    #: Lapses of a soft hold towards zero: rate (1/s) and mean duration (s).
    lapse_per_s: float
    lapse_s: float
    #: Tremor: std at rest and as a fraction of the current pressure.
    rest_noise: float
    tremor: float
    #: Hard pulses: peak level and spread, rise/release rate (1/s), hold (s), and
    #: the chance of blowing the wrong way.
    hard_level: float
    hard_spread: float
    pulse_slew_per_s: float
    pulse_hold_s: float
    wrong_direction_p: float
    #: Accidental hard spikes: rate (per minute), peak level and hold (s).
    accidental_hard_per_min: float
    spike_level: float
    spike_s: float


#: Wrong-way pulses are rare: in the paper's held-out data (8 participants, about 80 hard
#: pulses) no hard action was confidently taken for the other one (Table II), while a
#: pulse blown the wrong way is, in any window, the other hard action. A rate of a few
#: percent would have shown there; the profiles stay at or below 1 % (under one in 80).
PROFILES: dict[Severity, SipPuffProfile] = {
    Severity.ABLE_BODIED: SipPuffProfile(
        reaction_s=0.10, lag_s_per_unit=0.1, slew_per_s=4.0, tau_s=0.04,
        soft_level=0.15, level_spread=0.015, wander_std=0.012, wander_tau_s=0.6,
        lapse_per_s=0.0, lapse_s=0.15, rest_noise=0.0004, tremor=0.01,
        hard_level=0.80, hard_spread=0.04, pulse_slew_per_s=8.0, pulse_hold_s=0.15,
        wrong_direction_p=0.0, accidental_hard_per_min=0.0, spike_level=0.6, spike_s=0.06,
    ),
    Severity.MILD: SipPuffProfile(
        reaction_s=0.15, lag_s_per_unit=0.2, slew_per_s=3.0, tau_s=0.06,
        soft_level=0.15, level_spread=0.03, wander_std=0.03, wander_tau_s=0.5,
        lapse_per_s=0.05, lapse_s=0.2, rest_noise=0.0008, tremor=0.03,
        hard_level=0.78, hard_spread=0.06, pulse_slew_per_s=6.0, pulse_hold_s=0.2,
        wrong_direction_p=0.002, accidental_hard_per_min=0.6, spike_level=0.62, spike_s=0.08,
    ),
    Severity.MODERATE: SipPuffProfile(
        reaction_s=0.22, lag_s_per_unit=0.35, slew_per_s=2.0, tau_s=0.08,
        soft_level=0.15, level_spread=0.05, wander_std=0.06, wander_tau_s=0.4,
        lapse_per_s=0.12, lapse_s=0.3, rest_noise=0.0012, tremor=0.05,
        hard_level=0.74, hard_spread=0.09, pulse_slew_per_s=4.5, pulse_hold_s=0.25,
        wrong_direction_p=0.005, accidental_hard_per_min=2.0, spike_level=0.64, spike_s=0.1,
    ),
    Severity.SEVERE: SipPuffProfile(
        reaction_s=0.30, lag_s_per_unit=0.5, slew_per_s=1.4, tau_s=0.10,
        soft_level=0.15, level_spread=0.07, wander_std=0.09, wander_tau_s=0.35,
        lapse_per_s=0.25, lapse_s=0.4, rest_noise=0.0018, tremor=0.08,
        hard_level=0.70, hard_spread=0.12, pulse_slew_per_s=3.0, pulse_hold_s=0.3,
        wrong_direction_p=0.01, accidental_hard_per_min=5.0, spike_level=0.66, spike_s=0.12,
    ),
}  # fmt: skip


def resolve_profile(profile: SipPuffProfile | Severity | str) -> SipPuffProfile:
    """A profile itself, or the one of a severity given by enum or name."""
    if isinstance(profile, SipPuffProfile):
        return profile
    try:
        return PROFILES[Severity(profile)]
    except ValueError:
        known = ", ".join(s.value for s in Severity)
        raise ValueError(f"unknown severity {profile!r} (known: {known})") from None


@dataclass
class _Pulse:
    """One hard action in progress: wait (reaction), rise to the peak, hold."""

    action: SipPuff
    target: float
    wait: int
    hold: int
    started: bool = False
    rising: bool = True


class SipPuffOperator:
    """Turns intended actions, one per 1/120 s sample, into breath pressure."""

    RATE_HZ = 120.0

    def __init__(
        self,
        profile: SipPuffProfile | Severity | str,
        seed: int = 0,
        *,
        full_scale_pa: float = 4000.0,
    ) -> None:
        self.profile = resolve_profile(profile)
        self.full_scale_pa = full_scale_pa
        self.seed = seed
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Back to rest at zero pressure; a new seed gives a new person-day."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self._intent = SipPuff.NULL  # last intent passed to `step`
        self._behaviour = SipPuff.NULL  # what the person is doing now (null or soft)
        self._next = SipPuff.NULL
        self._react = 0  # samples until the person starts `_next`
        self._pulse: _Pulse | None = None
        self._queued: SipPuff | None = None
        self._releasing = False
        self._level = self.profile.soft_level
        self._lapse = 0
        self._spike = 0
        self._spike_target = 0.0
        self._wander = 0.0
        self._shake = 0.0
        self._c = 0.0  # the pressure the person produces, before tremor
        self._p = 0.0
        self._label = SipPuff.NULL

    @property
    def label(self) -> SipPuff:
        """The ground-truth action of the sample just produced: the one being acted on."""
        return self._label

    @property
    def busy(self) -> bool:
        """True while a hard pulse is being executed (it cannot be interrupted)."""
        return self._pulse is not None

    @property
    def pressure(self) -> float:
        """The last normalised pressure."""
        return self._p

    @property
    def pressure_pa(self) -> float:
        """The last pressure in Pa (sip positive)."""
        return self._p * self.full_scale_pa

    def step(self, intended: SipPuff) -> float:
        """Advance one sample with this intent; returns the normalised pressure."""
        intended = SipPuff(intended)
        if intended != self._intent:
            self._intent = intended
            self._on_intent(intended)
        self._advance()
        return self._p

    # -- intents ---------------------------------------------------------------

    def _on_intent(self, intended: SipPuff) -> None:
        if intended in HARD:
            self._react = 0  # the pulse replaces any pending change
            if self._pulse is None:
                self._pulse = self._new_pulse(intended)
            else:
                self._queued = intended
            return
        target = self.profile.soft_level * SIGN[intended]
        self._next = intended
        self._react = max(1, self._samples(self._latency(target)))

    def _latency(self, target: float) -> float:
        return self.profile.reaction_s + self.profile.lag_s_per_unit * abs(target - self._c)

    def _samples(self, seconds: float) -> int:
        return round(seconds * self.RATE_HZ)

    def _new_pulse(self, action: SipPuff) -> _Pulse:
        prof, rng = self.profile, self._rng
        peak = float(np.clip(prof.hard_level + prof.hard_spread * rng.standard_normal(), 0.35, 1))
        sign = SIGN[action] * (-1.0 if rng.random() < prof.wrong_direction_p else 1.0)
        hold = prof.pulse_hold_s * (1.0 + 0.2 * rng.standard_normal())
        return _Pulse(
            action=action,
            target=sign * peak,
            wait=self._samples(self._latency(sign * peak)),
            hold=max(1, self._samples(hold)),
        )

    def _start(self, behaviour: SipPuff) -> None:
        self._behaviour = behaviour
        self._lapse = 0
        if behaviour in SOFT:
            spread = self.profile.level_spread * self._rng.standard_normal()
            self._level = float(np.clip(self.profile.soft_level + spread, 0.01, 0.45))

    # -- dynamics --------------------------------------------------------------

    def _advance(self) -> None:
        prof, rng, dt = self.profile, self._rng, 1.0 / self.RATE_HZ
        z_wander, z_shake = rng.standard_normal(2)
        u_lapse, u_spike = rng.random(2)
        # Two Ornstein-Uhlenbeck processes: slow wander of a soft hold, fast tremor.
        self._wander = _ou(self._wander, prof.wander_std, prof.wander_tau_s, dt, z_wander)
        self._shake = _ou(self._shake, 1.0, _TREMOR_TAU_S, dt, z_shake)
        if self._react > 0:
            self._react -= 1
            if self._react == 0:
                self._start(self._next)

        fast = self._releasing
        target = self._steady_target()
        self._label = self._behaviour
        if self._pulse is not None:
            pulse = self._pulse
            pulse_target = self._pulse_target()
            if pulse_target is not None:
                target, fast, self._label = pulse_target, True, pulse.action
        elif self._spike > 0:
            self._spike -= 1
            self._releasing = self._spike == 0
            target, fast = self._spike_target, True
        else:
            self._maybe_slip(u_lapse, u_spike)
        if self._releasing and abs(self._c - target) < 0.05:
            self._releasing = False

        error = target - self._c
        if fast:
            limit = prof.pulse_slew_per_s * dt
        else:
            limit = prof.slew_per_s * dt
            error *= min(1.0, dt / prof.tau_s)
        self._c += max(-limit, min(limit, error))
        noise = (prof.rest_noise + prof.tremor * abs(self._c)) * self._shake
        self._p = max(-1.0, min(1.0, self._c + noise))

    def _steady_target(self) -> float:
        if self._behaviour not in SOFT:
            return 0.0
        if self._lapse > 0:
            self._lapse -= 1
            return 0.0
        return SIGN[self._behaviour] * max(0.0, self._level + self._wander)

    def _pulse_target(self) -> float | None:
        """The pulse's target, or None while the person has not reacted yet."""
        pulse = self._pulse
        assert pulse is not None
        if pulse.wait > 0:
            pulse.wait -= 1
            return None
        if not pulse.started:  # the person drops what they did, unless it is the next intent
            pulse.started = True
            if self._react > 0 or self._intent not in SOFT:
                self._behaviour = SipPuff.NULL
        if pulse.rising:
            pulse.rising = abs(pulse.target - self._c) > 1e-9
            return pulse.target
        pulse.hold -= 1
        if pulse.hold <= 0:
            self._pulse = None
            self._releasing = True
            if self._queued is not None:
                self._pulse, self._queued = self._new_pulse(self._queued), None
        return pulse.target

    def _maybe_slip(self, u_lapse: float, u_spike: float) -> None:
        prof, dt = self.profile, 1.0 / self.RATE_HZ
        if self._behaviour in SOFT and self._lapse == 0 and u_lapse < prof.lapse_per_s * dt:
            self._lapse = max(1, self._samples(prof.lapse_s * (0.5 + self._rng.random())))
        if u_spike < prof.accidental_hard_per_min * dt / 60.0:
            sign = SIGN[self._behaviour] or (1.0 if self._rng.random() < 0.5 else -1.0)
            peak = sign * (prof.spike_level + 0.05 * self._rng.standard_normal())
            rise = abs(peak - self._c) / prof.pulse_slew_per_s
            self._spike = self._samples(rise + prof.spike_s)
            self._spike_target = peak


def _ou(x: float, std: float, tau: float, dt: float, z: float) -> float:
    """One step of a stationary Ornstein-Uhlenbeck process with this std and time constant."""
    return x - x * dt / tau + std * math.sqrt(2 * dt / tau) * z


@dataclass
class SimulatedSession:
    """A 120 Hz pressure recording with the ground-truth intended action per sample."""

    t: npt.NDArray[np.float64]
    pressure: npt.NDArray[np.float64]
    intended: list[SipPuff]
    full_scale_pa: float = field(default=4000.0)

    @property
    def pressure_pa(self) -> npt.NDArray[np.float64]:
        return self.pressure * self.full_scale_pa


def simulate(
    sequence: Sequence[tuple[SipPuff, float]],
    profile: SipPuffProfile | Severity | str,
    seed: int = 0,
    *,
    full_scale_pa: float = 4000.0,
) -> SimulatedSession:
    """Run intents (action, seconds) in turn; `intended` holds the operator's labels."""
    operator = SipPuffOperator(profile, seed, full_scale_pa=full_scale_pa)
    pressure: list[float] = []
    labels: list[SipPuff] = []
    for action, seconds in sequence:
        for _ in range(round(seconds * operator.RATE_HZ)):
            pressure.append(operator.step(action))
            labels.append(operator.label)
    t = np.arange(len(pressure), dtype=np.float64) / operator.RATE_HZ
    return SimulatedSession(t, np.asarray(pressure, dtype=np.float64), labels, full_scale_pa)
