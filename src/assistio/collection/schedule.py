"""The prompts of the data collection task (paper section III-D) and its timing.

Prompts come in sets of three drawn from the Cartesian product of the actions, and
the 32 sets are resampled until every action is prompted equally often (within one,
since 96 prompts do not split evenly over five actions), so no action is starved.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from assistio.errors import ConfigurationError
from assistio.messages import SipPuff

#: Label order of the collection file: `intended` holds indices into this tuple.
ACTIONS: tuple[SipPuff, ...] = tuple(SipPuff)
HARD = frozenset({SipPuff.HARD_SIP, SipPuff.HARD_PUFF})
PROMPTS_PER_SET = 3
#: Candidate schedules drawn per batch while looking for a balanced one.
_BATCH = 2048
_MAX_BATCHES = 500

PromptSet = tuple[SipPuff, SipPuff, SipPuff]


@dataclass(frozen=True)
class TaskSettings:
    """Timing of the task: 32 sets with three breaks take the paper's 431 s (~7 min) on
    average, after a minute of familiarisation. How long depends on the person: for the
    simulated users 400 s mild, 420 s moderate, 470 s severe (lapses delay the holds)."""

    sets: int = 32
    #: A break after every this many sets (not after the last one).
    break_every: int = 8
    break_s: float = 20.0
    #: Time in the prompted soft band that carries the dot to the next prompt.
    soft_hold_s: float = 3.0
    #: Time at rest that completes a null prompt.
    null_hold_s: float = 2.0
    #: Each prompt's countdown: when it runs out the prompt is skipped as missed.
    prompt_timeout_s: float = 8.0
    #: "Get ready" countdown with the set already on screen. Ours: it sets the length of
    #: the task, which the paper gives (431 s with breaks) but not how it is made up.
    set_countdown_s: float = 4.5
    #: Rest after each completed prompt. No rest by default: the paper's dot moves straight on
    #: to the next prompt of the set, and the transitions between consecutive commands
    #: (lag, a release running into the next action) are what the model must learn; a rest
    #: between them hides the very transitions the filter meets in use.
    gap_s: float = 0.0
    #: Practice with raw-pressure feedback before collection (0: none).
    familiarisation_s: float = 60.0
    rate_hz: float = 120.0

    def __post_init__(self) -> None:
        if self.sets < 1 or self.break_every < 1:
            raise ConfigurationError("the task needs at least one set and break_every >= 1")
        timings = (self.break_s, self.soft_hold_s, self.null_hold_s, self.prompt_timeout_s,
                   self.set_countdown_s, self.gap_s, self.familiarisation_s)  # fmt: skip
        if min(timings) < 0 or self.prompt_timeout_s <= 0 or self.rate_hz <= 0:
            raise ConfigurationError("task durations must be >= 0 and the timeout > 0")


def schedule(
    seed: int, sets: int = 32, actions: tuple[SipPuff, ...] = ACTIONS
) -> tuple[PromptSet, ...]:
    """`sets` distinct prompt sets whose action counts differ by at most one.

    Rejection sampling as in the paper: draw sets from the product at random until
    the draw is balanced. Beyond the product's size sets repeat (practice sessions).
    """
    product = np.array(list(itertools.product(range(len(actions)), repeat=PROMPTS_PER_SET)))
    rng = np.random.default_rng([seed, 32])
    chosen: list[np.ndarray] = []
    remaining = sets
    while remaining > 0:
        take = min(remaining, len(product))
        chosen.append(_balanced_draw(product, take, len(actions), rng))
        remaining -= take
    rows = np.concatenate(chosen)
    return tuple(tuple(actions[i] for i in row) for row in rows)  # type: ignore[misc]


def _balanced_draw(
    product: np.ndarray, take: int, n_actions: int, rng: np.random.Generator
) -> np.ndarray:
    for _ in range(_MAX_BATCHES):
        picks = rng.random((_BATCH, len(product))).argsort(axis=1)[:, :take]
        drawn = product[picks].reshape(_BATCH, -1)
        counts = np.stack([(drawn == a).sum(axis=1) for a in range(n_actions)], axis=1)
        ok = np.flatnonzero(counts.max(axis=1) - counts.min(axis=1) <= 1)
        if ok.size:
            return product[picks[ok[0]]]
    raise RuntimeError(f"no balanced draw of {take} prompt sets found")  # pragma: no cover


def practice(seed: int) -> tuple[PromptSet, ...]:
    """Sets for familiarisation: every action early, from a stream apart from collection's."""
    return schedule(seed + 1_000_003, sets=len(ACTIONS) * 2)
