"""The simulated sip/puff user shows the paper's five operation characteristics."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from assistio.filters.threshold_map import Thresholds, classify
from assistio.messages import SipPuff
from assistio_sims.operators import PROFILES, Severity, SipPuffOperator, simulate
from assistio_sims.operators.confusion import confusion, measure

S = SipPuff
BREEZE = Thresholds.from_device("breeze")
SEVERITIES = list(Severity)
RATE = SipPuffOperator.RATE_HZ


def mixed_sequence(repeats: int = 4) -> list[tuple[SipPuff, float]]:
    block = [
        (S.NULL, 1.0), (S.SOFT_SIP, 3.0), (S.NULL, 1.0), (S.HARD_PUFF, 1.0), (S.NULL, 1.0),
        (S.SOFT_PUFF, 3.0), (S.NULL, 1.0), (S.HARD_SIP, 1.0),
    ]  # fmt: skip
    return block * repeats


def hard_onsets(actions: list[SipPuff]) -> int:
    return sum(
        1 for k, a in enumerate(actions) if a in (S.HARD_SIP, S.HARD_PUFF) and actions[k - 1] != a
    )


def segments(labels: list[SipPuff], action: SipPuff) -> list[range]:
    """Index ranges where `labels` equals `action`."""
    found, start = [], None
    for k, label in enumerate([*labels, None]):
        if label == action and start is None:
            start = k
        elif label != action and start is not None:
            found.append(range(start, k))
            start = None
    return found


def test_same_seed_same_signal_different_seed_different() -> None:
    seq = mixed_sequence(2)
    a, b = simulate(seq, "moderate", seed=7), simulate(seq, Severity.MODERATE, seed=7)
    assert np.array_equal(a.pressure, b.pressure) and a.intended == b.intended
    assert not np.array_equal(a.pressure, simulate(seq, "moderate", seed=8).pressure)
    op = SipPuffOperator(PROFILES[Severity.MODERATE], seed=7)
    first = [op.step(action) for action, s in seq for _ in range(round(s * RATE))]
    op.reset()
    assert [op.step(action) for action, s in seq for _ in range(round(s * RATE))] == first
    assert np.array_equal(first, a.pressure)
    assert a.pressure_pa == pytest.approx(a.pressure * 4000.0)
    assert len(a.t) == len(a.intended) == len(a.pressure) and a.t[1] == pytest.approx(1 / RATE)


def test_unknown_severity_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown severity"):
        SipPuffOperator("heroic")


@pytest.mark.parametrize("severity", SEVERITIES)
def test_one_hard_intent_gives_exactly_one_pulse(severity: Severity) -> None:
    op = SipPuffOperator(severity, seed=1)
    busy, labels, pressure = [], [], []
    for action, seconds in [(S.NULL, 0.5), (S.HARD_PUFF, 1.0), (S.HARD_PUFF, 2.0), (S.NULL, 1.5)]:
        for _ in range(round(seconds * RATE)):
            pressure.append(op.step(action))
            busy.append(op.busy)
            labels.append(op.label)
    starts = sum(1 for k in range(1, len(busy)) if busy[k] and not busy[k - 1])
    assert starts == 1 and not busy[-1]
    assert len(segments(labels, S.HARD_PUFF)) == 1 and labels[-1] == S.NULL
    assert abs(pressure[-1]) < 0.05  # back to rest
    if severity is Severity.ABLE_BODIED:
        assert hard_onsets(measure(np.array(pressure), BREEZE)) == 1


def test_a_soft_intent_during_a_pulse_follows_it() -> None:
    op = SipPuffOperator("able-bodied", seed=0)
    labels = []
    for action, seconds in [(S.HARD_SIP, 0.05), (S.SOFT_PUFF, 3.0)]:
        for _ in range(round(seconds * RATE)):
            op.step(action)
            labels.append(op.label)
    assert labels[0] == S.NULL and S.HARD_SIP in labels  # the pulse starts after the reaction
    assert labels[-1] == S.SOFT_PUFF and not op.busy
    assert classify(op.pressure, BREEZE) == S.SOFT_PUFF


def quiet(severity: Severity) -> object:
    """The severity's timing without any randomness in the pressure."""
    return dataclasses.replace(
        PROFILES[severity], level_spread=0, wander_std=0, lapse_per_s=0, rest_noise=0,
        tremor=0, accidental_hard_per_min=0, hard_spread=0, wrong_direction_p=0,
    )  # fmt: skip


def run(op: SipPuffOperator, plan: list[tuple[SipPuff, float]]) -> tuple[np.ndarray, list]:
    pressure, labels = [], []
    for action, seconds in plan:
        for _ in range(round(seconds * RATE)):
            pressure.append(op.step(action))
            labels.append(op.label)
    return np.array(pressure), labels


@pytest.mark.parametrize("severity", [Severity.MILD, Severity.SEVERE])
def test_the_label_changes_when_the_person_starts_acting(severity: Severity) -> None:
    """Until the reaction the person is still doing the previous action, then the new one."""
    op = SipPuffOperator(quiet(severity), seed=0)  # type: ignore[arg-type]
    p, labels = run(op, [(S.NULL, 1.0), (S.SOFT_SIP, 2.0), (S.SOFT_PUFF, 2.0)])
    prof, start, change = op.profile, round(RATE), round(3 * RATE)
    onset = start + labels[start:].index(S.SOFT_SIP)
    assert (onset - start) / RATE == pytest.approx(
        prof.reaction_s + prof.lag_s_per_unit * prof.soft_level, abs=1.5 / RATE
    )
    assert set(labels[start:onset]) == {S.NULL} and np.all(p[:onset] == 0)
    assert p[onset] > 0  # the first soft-sip sample is the first that moves
    switch = change + labels[change:].index(S.SOFT_PUFF)
    assert (switch - change) / RATE == pytest.approx(
        prof.reaction_s + prof.lag_s_per_unit * 2 * prof.soft_level, abs=1.5 / RATE
    )
    assert set(labels[onset:switch]) == {S.SOFT_SIP}
    assert p[switch - 1] == pytest.approx(prof.soft_level)  # still holding the sip
    assert p[switch] < p[switch - 1] and set(labels[switch:]) == {S.SOFT_PUFF}


@pytest.mark.parametrize("severity", [Severity.MILD, Severity.SEVERE])
def test_a_hard_label_covers_the_pulse_produced_not_its_release(severity: Severity) -> None:
    op = SipPuffOperator(quiet(severity), seed=0)  # type: ignore[arg-type]
    p, labels = run(op, [(S.NULL, 1.0), (S.HARD_PUFF, 0.2), (S.NULL, 2.0)])
    (pulse,) = segments(labels, S.HARD_PUFF)
    prof = op.profile
    assert set(labels[: pulse.start]) == {S.NULL} and np.all(p[: pulse.start] == 0)
    assert (pulse.start - RATE) / RATE == pytest.approx(
        prof.reaction_s + prof.lag_s_per_unit * prof.hard_level, abs=1.5 / RATE
    )
    assert p[pulse.start] < 0  # the first hard sample is the first that moves
    peak = -prof.hard_level
    rise = [k for k in pulse if p[k] > peak]
    assert np.all(np.diff(p[rise]) < 0) and p[pulse.stop - 1] == pytest.approx(peak)
    held = (len(pulse) - len(rise)) / RATE  # the hold varies by 20 % from pulse to pulse
    assert 0.5 * prof.pulse_hold_s < held < 1.6 * prof.pulse_hold_s
    # The release, through the dead and the soft band, is the person back at rest.
    after = p[pulse.stop :]
    assert set(labels[pulse.stop :]) == {S.NULL}
    assert np.any(np.abs(after) <= BREEZE.soft_max) and np.any(np.abs(after) > BREEZE.soft_max)
    assert np.all(np.diff(after[after < -0.01]) > 0)


def test_a_wrong_way_pulse_keeps_the_intended_label() -> None:
    profile = dataclasses.replace(quiet(Severity.SEVERE), wrong_direction_p=1.0)  # type: ignore[arg-type]
    op = SipPuffOperator(profile, seed=0)
    p, labels = run(op, [(S.NULL, 0.5), (S.HARD_SIP, 0.2), (S.NULL, 1.5)])
    (pulse,) = segments(labels, S.HARD_SIP)
    assert np.all(p[pulse] < 0) and p.min() == pytest.approx(-profile.hard_level)


def test_hard_pulses_are_shorter_than_soft_holds() -> None:
    session = simulate(mixed_sequence(), "mild", seed=2)
    pulses = segments(session.intended, S.HARD_PUFF) + segments(session.intended, S.HARD_SIP)
    holds = segments(session.intended, S.SOFT_SIP) + segments(session.intended, S.SOFT_PUFF)
    assert len(pulses) == len(holds) == 8
    assert max(len(r) for r in pulses) / RATE < 1.0 <= 2.5 < min(len(r) for r in holds) / RATE
    # The part of a pulse actually in hard is short.
    in_hard = [np.sum(np.abs(session.pressure[r]) >= BREEZE.hard_min) / RATE for r in pulses]
    assert 0 < np.median(in_hard) < 0.5


@pytest.mark.parametrize("severity", SEVERITIES)
def test_pulse_passes_through_the_soft_band_before_hard(severity: Severity) -> None:
    session = simulate(mixed_sequence(), severity, seed=3)
    measured = measure(session.pressure, BREEZE)
    labels = session.intended[::2]
    passed = 0
    for hard, soft in ((S.HARD_PUFF, S.SOFT_PUFF), (S.HARD_SIP, S.SOFT_SIP)):
        for pulse in segments(labels, hard):
            got = [measured[k] for k in pulse]
            if hard in got:
                passed += soft in got[: got.index(hard)]
    assert passed >= 6  # of 8 pulses; a wrong-way or too weak pulse may miss hard


def settle_time(profile: object, start: SipPuff, to: SipPuff) -> float:
    """Seconds from a change of intent until the pressure is within 0.01 of its level."""
    op = SipPuffOperator(profile, seed=0)  # type: ignore[arg-type]
    for _ in range(round(2 * RATE)):
        op.step(start)
    target = op.profile.soft_level * (1 if to == S.SOFT_SIP else -1)
    for k in range(round(3 * RATE)):
        if abs(op.step(to) - target) < 0.01:
            return k / RATE
    raise AssertionError("never settled")


@pytest.mark.parametrize("severity", SEVERITIES)
def test_lag_grows_with_the_pressure_difference(severity: Severity) -> None:
    quiet = dataclasses.replace(
        PROFILES[severity], level_spread=0, wander_std=0, lapse_per_s=0, rest_noise=0,
        tremor=0, accidental_hard_per_min=0,
    )  # fmt: skip
    small = settle_time(quiet, S.NULL, S.SOFT_SIP)
    large = settle_time(quiet, S.SOFT_PUFF, S.SOFT_SIP)
    assert large > small + 0.05


def test_lag_is_visible_in_the_measured_actions() -> None:
    """Soft-puff to soft-sip takes longer to register than null to soft-sip."""
    delays: dict[SipPuff, list[int]] = {S.NULL: [], S.SOFT_PUFF: []}
    for seed in range(6):
        for before in delays:
            session = simulate([(before, 2.0), (S.SOFT_SIP, 2.0)], "moderate", seed)
            after = measure(session.pressure, BREEZE)[round(RATE) :]
            delays[before].append(after.index(S.SOFT_SIP))
    assert np.mean(delays[S.SOFT_PUFF]) > np.mean(delays[S.NULL]) + 5  # 60 Hz samples


def soft_variance(severity: Severity) -> float:
    session = simulate([(S.NULL, 0.5), (S.SOFT_SIP, 20.0)], severity, seed=4)
    return float(np.var(session.pressure[round(1.5 * RATE) :]))


def test_sustained_soft_pressure_varies_more_with_severity() -> None:
    variances = [soft_variance(s) for s in SEVERITIES]
    assert variances == sorted(variances) and variances[-1] > 10 * variances[0]


def test_accidental_hard_actions_grow_with_severity() -> None:
    seq = [(S.NULL, 2.0), (S.SOFT_SIP, 3.0), (S.NULL, 2.0), (S.SOFT_PUFF, 3.0)] * 18  # 3 min
    onsets = [
        sum(hard_onsets(measure(simulate(seq, s, seed).pressure, BREEZE)) for seed in range(2))
        for s in SEVERITIES
    ]
    assert onsets[0] == 0 and 0 < onsets[1] < onsets[2] < onsets[3]


def test_confusion_trends_grow_with_severity() -> None:
    seeds = range(3)
    results = {s: [confusion(s, seed, seconds=180.0) for seed in seeds] for s in SEVERITIES}
    switches = [np.mean([r.unintended_per_min for r in results[s]]) for s in SEVERITIES]
    drops = [np.mean([r.soft_null_rate for r in results[s]]) for s in SEVERITIES]
    assert switches == sorted(switches) and len(set(switches)) == 4
    assert drops == sorted(drops) and len(set(drops)) == 4
    able = results[Severity.ABLE_BODIED]
    assert min(r.steady_accuracy for r in able) > 0.95
    assert switches[0] < 0.2
    # The matrix carries the characteristic errors: hard intents read as soft on the way.
    severe = results[Severity.SEVERE][0]
    assert severe.row_percent()[0, 1] > 1 and severe.row_percent()[4, 3] > 1


def test_measure_quantises_to_counts_and_decimates() -> None:
    pressure = np.array([0.003, 0.9, 0.2, 0.9, 0.31, 0.9, -0.6, 0.9])  # odd samples dropped
    # 0.003 would be soft but is below half a count (1/127); 0.31 reads 39/127, dead band.
    assert classify(0.003, BREEZE) is S.SOFT_SIP
    assert measure(pressure, BREEZE) == [S.NULL, S.SOFT_SIP, S.NULL, S.HARD_PUFF]


def test_confusion_command_prints_every_severity() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "assistio_sims.cli", "confusion", "--seconds", "60"],
        capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    for severity in SEVERITIES:
        assert f"{severity.value} (" in done.stdout
    assert done.stdout.count("unintended mode switches") == 4
