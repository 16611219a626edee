"""Confusion of the standard threshold map against a simulated user's intent.

A balanced prompt session like the paper's data collection (section III-D) is
breathed by the simulated operator, read the way the Breeze reports it (8-bit
counts), cut to the 60 Hz action rate and classified with the standard map; the
result shows which errors the map makes for each severity.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from assistio.filters.threshold_map import Thresholds, classify
from assistio.messages import SipPuff
from assistio_sims.operators.sip_puff import HARD, SOFT, Severity, SipPuffOperator, simulate

#: Rows and columns of the matrix, from sip to puff.
ORDER = (SipPuff.HARD_SIP, SipPuff.SOFT_SIP, SipPuff.NULL, SipPuff.SOFT_PUFF, SipPuff.HARD_PUFF)
FULL_SCALE_COUNT = 127  # the Breeze reports signed 8-bit counts
DECIMATE = 2  # 120 Hz pressure to 60 Hz actions
ACTION_HZ = SipPuffOperator.RATE_HZ / DECIMATE
#: After each change of the intended action this much is a transition (s).
TRANSITION_S = 0.25


def prompt_sequence(seconds: float, seed: int = 0) -> list[tuple[SipPuff, float]]:
    """Balanced random prompts: soft held 2–4 s, hard as one pulse, rest between."""
    rng = np.random.default_rng([seed, 3])
    sequence: list[tuple[SipPuff, float]] = [(SipPuff.NULL, 1.0)]
    total = 1.0
    while total < seconds:
        for action in rng.permutation(len(ORDER)):
            prompt = ORDER[action]
            if prompt in SOFT:
                hold = float(rng.uniform(2.0, 4.0))
            elif prompt in HARD:
                hold = 1.0  # held until the prompt clears; the operator pulses once
            else:
                hold = float(rng.uniform(1.0, 2.0))
            rest = float(rng.uniform(0.5, 1.5))
            sequence += [(prompt, hold), (SipPuff.NULL, rest)]
            total += hold + rest
    return sequence


def measure(pressure: npt.NDArray[np.float64], thresholds: Thresholds) -> list[SipPuff]:
    """The standard map's actions at 60 Hz from 120 Hz normalised pressure."""
    counts = np.round(np.clip(pressure, -1, 1) * FULL_SCALE_COUNT) / FULL_SCALE_COUNT
    return [classify(float(p), thresholds) for p in counts[::DECIMATE]]


@dataclass(frozen=True)
class ConfusionResult:
    """Counts (rows intended, columns measured, in `ORDER`) and summary rates."""

    severity: Severity
    counts: npt.NDArray[np.int64]
    minutes: float
    unintended_switches: int
    soft_null_rate: float
    accuracy: float
    steady_accuracy: float

    @property
    def unintended_per_min(self) -> float:
        return self.unintended_switches / self.minutes

    def row_percent(self) -> npt.NDArray[np.float64]:
        rows = self.counts.sum(axis=1, keepdims=True)
        return 100.0 * self.counts / np.maximum(rows, 1)


def unintended_switches(intended: list[SipPuff], measured: list[SipPuff]) -> int:
    """Measured hard onsets that are not the first one of an intended pulse."""
    count, credited, previous = 0, False, SipPuff.NULL
    for k, (want, got) in enumerate(zip(intended, measured, strict=True)):
        if k > 0 and want != intended[k - 1]:
            credited = False  # a new intended segment may earn one switch
        if got in HARD and got != previous:
            if got == want and not credited:
                credited = True
            else:
                count += 1
        previous = got
    return count


def steady_mask(intended: list[SipPuff]) -> npt.NDArray[np.bool_]:
    """Samples at least `TRANSITION_S` after the last change of intent."""
    guard = round(TRANSITION_S * ACTION_HZ)
    mask = np.ones(len(intended), dtype=bool)
    for k in range(1, len(intended)):
        if intended[k] != intended[k - 1]:
            mask[k : k + guard] = False
    return mask


def confusion(
    severity: Severity | str,
    seed: int = 0,
    seconds: float = 300.0,
    thresholds: Thresholds | None = None,
) -> ConfusionResult:
    """Simulate a prompt session and score the standard map against the intent."""
    severity = Severity(severity)
    thresholds = thresholds or Thresholds.from_device("breeze")
    session = simulate(prompt_sequence(seconds, seed), severity, seed)
    intended = session.intended[::DECIMATE]
    measured = measure(session.pressure, thresholds)
    index = {action: i for i, action in enumerate(ORDER)}
    counts = np.zeros((len(ORDER), len(ORDER)), dtype=np.int64)
    for want, got in zip(intended, measured, strict=True):
        counts[index[want], index[got]] += 1
    hit = np.array([w == g for w, g in zip(intended, measured, strict=True)])
    soft = np.array([w in SOFT for w in intended])
    null = np.array([g == SipPuff.NULL for g in measured])
    steady = steady_mask(intended)
    return ConfusionResult(
        severity=severity,
        counts=counts,
        minutes=len(intended) / ACTION_HZ / 60.0,
        unintended_switches=unintended_switches(intended, measured),
        soft_null_rate=float((soft & null).sum() / max(soft.sum(), 1)),
        accuracy=float(hit.mean()),
        steady_accuracy=float(hit[steady].mean()),
    )


def format_result(result: ConfusionResult) -> str:
    """The matrix as row percentages with the summary line below."""
    width = 10
    lines = [
        f"{result.severity.value} ({result.minutes:.1f} min, rows intended, columns measured, %)",
        "intended".ljust(width) + "".join(a.value.rjust(width) for a in ORDER) + "   samples",
    ]
    for action, row, n in zip(ORDER, result.row_percent(), result.counts.sum(axis=1), strict=True):
        lines.append(
            action.value.ljust(width) + "".join(f"{v:{width}.1f}" for v in row) + f"{n:10d}"
        )
    lines.append(
        f"unintended mode switches {result.unintended_per_min:.2f}/min "
        f"({result.unintended_switches}), soft-to-null {100 * result.soft_null_rate:.1f} %, "
        f"accuracy {100 * result.accuracy:.1f} % "
        f"({100 * result.steady_accuracy:.1f} % outside transitions)"
    )
    return "\n".join(lines)


def report(severities: Iterable[Severity | str], seed: int = 0, seconds: float = 300.0) -> str:
    """The formatted results of several severities, one block each."""
    return "\n\n".join(format_result(confusion(s, seed, seconds)) for s in severities)
