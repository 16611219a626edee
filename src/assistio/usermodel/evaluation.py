"""Offline evaluation of a user model on held-out collection data (paper V-A, Table II, Fig. 7).

Both maps are scored against the ground-truth label of every held-out window: the
standard threshold map, and the interface-aware map of Algorithm 1 (`runtime.assist`,
the filter's own rule) fed back its own previous command, as at run time (the intended
previous action would flatter it: it nearly always equals the target). The map's
accuracy is that of what passes the filter's guards to the robot (`executed`).
`closed_loop` is shared with training, whose closed-loop rounds learn from it.
Table II splits the model's inferences on the prompted (non-null) windows into
correct/wrong × confident (H < ε)/uncertain, per action; `plot` draws Fig. 7.

Algorithm 1 depends on its own past only through the previous action, one of five, so
the model runs once per possible previous action over all windows (batched) and the
sequential part only picks among those decisions.

`open_loop` is the paper's test protocol instead (III-D: the test windows carry the
intended previous action; only "at deployment time" is the executed one used): each
window alone, given its previous action. With the intended one it measures how well a
model copies the context it is handed, which a model trained only on that context does
almost perfectly and then, fed its own commands, locks onto its own mistakes: kept to
reproduce the paper's Table II, not to judge a model for deployment.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from assistio.usermodel.dataset import ACTIONS, OUTPUTS, TO_OUTPUT, Windows, split_by_time
from assistio.usermodel.runtime import HARD, SIDE, Decision, UserModel, assist

Ints = npt.NDArray[np.int64]
CATEGORIES = ("correct-confident", "correct-uncertain", "wrong-confident", "wrong-uncertain")


def accuracy(truth: npt.ArrayLike, actions: npt.ArrayLike) -> float:
    """Fraction of samples whose action is the intended one."""
    truth, actions = np.asarray(truth), np.asarray(actions)
    return float((truth == actions).mean()) if truth.size else float("nan")


def run_sequence(decisions: Sequence[Decision], restart: npt.ArrayLike,
                 restart_previous: npt.ArrayLike) -> Decision:  # fmt: skip
    """Algorithm 1 along a sequence: `decisions[a]` is every row's decision had action a
    been commanded just before; where `restart` is set (a new stretch of samples) the
    previous action is `restart_previous` instead of the last commanded one."""
    restart = np.asarray(restart, bool)
    again = np.asarray(restart_previous, np.int64)
    commanded_by = np.stack([d.commanded for d in decisions])
    n = commanded_by.shape[1]
    chosen = np.empty(n, np.int64)
    previous = int(again[0]) if n else 0
    for k in range(n):
        if restart[k]:
            previous = int(again[k])
        chosen[k] = previous
        previous = int(commanded_by[previous, k])
    rows = np.arange(n)

    def pick(field: str) -> npt.NDArray[Any]:
        return np.stack([getattr(d, field) for d in decisions])[chosen, rows]

    return Decision(**{f.name: pick(f.name) for f in fields(Decision)})


@dataclass(frozen=True)
class ConfidenceTable:
    """Counts per intended action (rows) in the four `CATEGORIES`: Table II."""

    actions: tuple[str, ...]
    counts: Ints  # (actions, 4)

    def percent(self) -> npt.NDArray[np.float64]:
        """Row percentages (NaN for an action without samples)."""
        rows = self.counts.sum(axis=1, keepdims=True)
        return np.where(rows > 0, 100.0 * self.counts / np.maximum(rows, 1), np.nan)

    def mean_percent(self) -> npt.NDArray[np.float64]:
        """The four percentages averaged over the actions, each weighing one, as Table II."""
        percent = self.percent()
        present = ~np.isnan(percent[:, 0])
        return percent[present].mean(axis=0) if present.any() else np.full(4, np.nan)

    def format(self) -> str:
        lines = ["intended    " + "".join(f"{c:>19}" for c in CATEGORIES) + "  samples"]
        for action, row, n in zip(self.actions, self.percent(), self.counts.sum(axis=1),
                                  strict=True):  # fmt: skip
            lines.append(f"{action:<12}" + "".join(f"{v:18.1f}%" for v in row) + f"{n:9d}")
        lines.append(f"{'mean':<12}" + "".join(f"{v:18.1f}%" for v in self.mean_percent()))
        return "\n".join(lines)


def confidence_table(
    truth: npt.ArrayLike,
    inferred: npt.ArrayLike,
    entropy: npt.ArrayLike,
    epsilon: float,
    actions: Sequence[str] = OUTPUTS,
) -> ConfidenceTable:
    """Table II from class indices into `actions` and the normalised entropies."""
    truth, inferred = np.asarray(truth, np.int64), np.asarray(inferred, np.int64)
    correct = truth == inferred
    confident = np.asarray(entropy) < epsilon
    category = np.where(correct, np.where(confident, 0, 1), np.where(confident, 2, 3))
    counts = np.zeros((len(actions), len(CATEGORIES)), np.int64)
    np.add.at(counts, (truth, category), 1)
    return ConfidenceTable(tuple(actions), counts)


def wrong_way(windows: Windows) -> npt.NDArray[np.bool_]:
    """Windows of an intended hard action whose pressure lies on the other side.

    A pulse blown the wrong way looks exactly like the other hard action, so no model can
    get it right and a sure one is wrong-confident. A diagnostic of Table II, never a
    filter on what is scored.
    """
    target = windows.target.astype(np.int64)
    return np.isin(target, HARD) & (np.sign(windows.pressure.sum(axis=1)) == -SIDE[target])


@dataclass(frozen=True)
class Evaluation:
    """A model on held-out windows: both maps' accuracy (Fig. 7) and Table II."""

    windows: int
    standard: float
    interface_aware: float
    replaced: float  # share of windows where the model decided (H < ε, measured not null)
    table: ConfidenceTable
    #: Each window scored alone with a given previous action (`open_loop`), not fed back.
    open_loop: bool = False
    #: Table II counts of the windows of pulses blown the wrong way (`wrong_way`) alone.
    wrong_way: ConfidenceTable | None = None
    #: Table II counts of the windows where the filter changed what reached the robot.
    changed: ConfidenceTable | None = None

    @property
    def correct_confident(self) -> float:
        return float(self.table.mean_percent()[0])

    @property
    def wrong_confident(self) -> float:
        return float(self.table.mean_percent()[2])

    @property
    def wrong_uncertain(self) -> float:
        return float(self.table.mean_percent()[3])

    @property
    def wrong_confident_wrong_way(self) -> float:
        """The part of `wrong_confident` (percentage points) on wrong-way pulses."""
        return self._wrong_confident_part(self.wrong_way)

    @property
    def wrong_confident_changed(self) -> float:
        """The part of `wrong_confident` (percentage points) where the filter replaced the
        measured action by the wrong one: the harm the paper's P guards against. The rest
        is the model agreeing with a wrong measurement (or a guard keeping it), where the
        robot gets what the standard map would have sent."""
        return self._wrong_confident_part(self.changed)

    def _wrong_confident_part(self, part: ConfidenceTable | None) -> float:
        """Wrong-confident of the windows in `part`, as points of the mean over actions."""
        if part is None:
            return float("nan")
        rows = self.table.counts.sum(axis=1)
        present = rows > 0
        share = 100.0 * part.counts[:, 2] / np.maximum(rows, 1)
        return float(share[present].mean()) if present.any() else float("nan")

    def format(self) -> str:
        how = ("each window alone with the given previous action (open loop, the paper's "
               "test protocol)" if self.open_loop else "Algorithm 1 fed its own commands")
        return "\n".join([
            f"held-out windows {self.windows} ({how}): mapping accuracy standard map "
            f"{100 * self.standard:.1f} %, interface-aware map {100 * self.interface_aware:.1f} %"
            f" (the model decided {100 * self.replaced:.1f} % of them)",
            "model predictions on prompted windows (Table II, % of each action):",
            self.table.format(),
            f"of the mean wrong-confident, {self.wrong_confident_wrong_way:.2f} points are hard "
            "pulses blown the wrong way (pressure on the other side), and in "
            f"{self.wrong_confident_changed:.2f} points the filter changed the measured action",
        ])  # fmt: skip


def held_out(windows: Windows, *, whole: bool = False) -> Windows:
    """The last 20 % by time (the paper's test split), or every window of another session."""
    return windows if whole else split_by_time(windows, 0.8)[1]


def closed_loop(model: UserModel, windows: Windows, epsilon: float | None = None, *,
                switch_past_soft: bool = True) -> tuple[Decision, Ints]:  # fmt: skip
    """Algorithm 1 run over `windows` in time order, fed its own commands.

    Returns the decisions and the previous action each window was given: what the filter
    would have fed the model there. Each stretch of consecutive samples (split by breaks
    or a split's edge) starts from the standard map's previous action. The rules of the
    filter apply (`runtime.assist`): a null at rest is kept and, with `switch_past_soft`
    (the filter's default), a mode switch needs the breath past soft on its side.
    """
    epsilon = model.epsilon if epsilon is None else epsilon
    decisions = [_decide(model, windows, np.full(len(windows), p), epsilon, switch_past_soft)
                 for p in range(len(ACTIONS))]  # fmt: skip
    restart = np.ones(len(windows), bool)
    restart[1:] = np.diff(windows.end) != 1  # a break or the edge of the split
    ran = run_sequence(decisions, restart, windows.previous_measured)
    previous = np.empty(len(windows), np.int64)
    previous[1:] = ran.commanded[:-1]
    previous[restart] = windows.previous_measured[restart]
    return ran, previous


def open_loop(
    model: UserModel,
    windows: Windows,
    previous: npt.ArrayLike,
    epsilon: float | None = None,
    *,
    switch_past_soft: bool = True,
) -> Decision:
    """Algorithm 1 on each window alone, given its previous action (ACTIONS indices).

    With `windows.previous`, the intended previous action, this is the paper's test
    protocol; the filter's rules apply as in `closed_loop`.
    """
    epsilon = model.epsilon if epsilon is None else epsilon
    previous = np.broadcast_to(np.asarray(previous, np.int64), (len(windows),))
    return _decide(model, windows, previous, epsilon, switch_past_soft)


def _decide(model: UserModel, windows: Windows, previous: Ints, epsilon: float,
            switch_past_soft: bool) -> Decision:  # fmt: skip
    """`runtime.assist` on every window with these previous actions."""
    last = windows.pressure[:, -1]
    side = model.switch_side(last) if switch_past_soft else None
    probabilities = model.predict(windows.pressure, previous)
    return assist(probabilities, windows.measured, epsilon, model.keeps_null(last), side)


@dataclass(frozen=True)
class Scores:
    """How a model does in closed loop, as a few numbers (training metadata, tuning).

    `correct_confident` and `wrong_confident` are the paper's A_w and P over the prompted
    windows; `ia_map` and `standard` the two maps' accuracy over every window.
    """

    windows: int
    accuracy: float
    correct_confident: float
    wrong_confident: float
    ia_map: float
    standard: float


def score(model: UserModel, windows: Windows, epsilon: float | None = None) -> Scores:
    """Scores of Algorithm 1 run over `windows` with `model`, fed its own commands."""
    epsilon = model.epsilon if epsilon is None else epsilon
    if len(windows) == 0:
        return Scores(0, *(float("nan"),) * 5)
    ran, _ = closed_loop(model, windows, epsilon)
    target = windows.target.astype(np.int64)
    prompted = TO_OUTPUT[target] >= 0
    correct = (ran.inferred == target)[prompted]
    confident = (ran.entropy < epsilon)[prompted]
    return Scores(
        windows=len(windows),
        accuracy=accuracy(target[prompted], ran.inferred[prompted]),
        correct_confident=float((correct & confident).mean()) if prompted.any() else np.nan,
        wrong_confident=float((~correct & confident).mean()) if prompted.any() else np.nan,
        ia_map=accuracy(target, ran.executed),
        standard=accuracy(target, windows.measured),
    )


def evaluate(model: UserModel, windows: Windows, epsilon: float | None = None, *,
             previous: npt.ArrayLike | None = None) -> Evaluation:  # fmt: skip
    """Score the standard map and Algorithm 1 on `windows`: fed its own previous commands
    (as deployed), or with `previous` each window alone given that previous action
    (`open_loop`; `windows.previous` is the paper's protocol)."""
    epsilon = model.epsilon if epsilon is None else epsilon
    if previous is None:
        ran, _ = closed_loop(model, windows, epsilon)
    else:
        ran = open_loop(model, windows, previous, epsilon)
    target = windows.target.astype(np.int64)
    prompted = TO_OUTPUT[target] >= 0

    def table(rows: npt.NDArray[np.bool_]) -> ConfidenceTable:
        return confidence_table(TO_OUTPUT[target[rows]], TO_OUTPUT[ran.inferred[rows]],
                                ran.entropy[rows], epsilon)  # fmt: skip

    return Evaluation(
        windows=len(windows),
        standard=accuracy(target, windows.measured),
        interface_aware=accuracy(target, ran.executed),
        replaced=float(ran.replaced.mean()) if len(windows) else float("nan"),
        table=table(prompted),
        wrong_way=table(prompted & wrong_way(windows)),
        changed=table(prompted & (ran.executed != windows.measured)),
        open_loop=previous is not None,
    )


def plot(results: Sequence[tuple[str, float, float]], path: str | Path,
         title: str = "Interface-level command mapping accuracy") -> Path:  # fmt: skip
    """Fig. 7: standard-map and interface-aware accuracy side by side, one pair per user."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display, no GUI toolkit
    import matplotlib.pyplot as plt

    x = np.arange(len(results))
    std = [100 * r[1] for r in results]
    ia = [100 * r[2] for r in results]
    fig, ax = plt.subplots(figsize=(max(4.0, 0.55 * len(results) + 2.5), 3.8), layout="constrained")
    ax.bar(x - 0.2, std, 0.4, label="Std-Map", color="#9e9e9e")
    ax.bar(x + 0.2, ia, 0.4, label="IA-Map", color="#3949ab")
    ax.set_xticks(x, [r[0] for r in results], rotation=45 if len(results) > 5 else 0,
                  ha="right" if len(results) > 5 else "center")  # fmt: skip
    ax.set_ylabel("mapping accuracy (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.legend(loc="lower right")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
