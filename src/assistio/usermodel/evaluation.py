"""Offline evaluation of a user model on held-out collection data (paper V-A).

Two maps are scored against the ground-truth label of every held-out sample: the
standard threshold map, and the interface-aware map of Algorithm 1 fed back its own
previously *executed* action, as it is at run time (training sees the previous
intended action; evaluating with it would flatter the model). Table II splits the
model's inferences by correct/wrong and confident (H < epsilon)/uncertain, per action;
`plot` draws the accuracies like Fig. 7.

Algorithm 1 depends on its own output only through the previous action, which takes
one of a few values, so the model is run once per possible previous action over all
windows (batched) and the sequential part just picks among those answers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

Ints = npt.NDArray[np.int64]
Floats = npt.NDArray[np.float64]
CATEGORIES = ("correct-confident", "correct-uncertain", "wrong-confident", "wrong-uncertain")


def normalised_entropy(probs: npt.ArrayLike) -> Floats:
    """Entropy of each row over log(classes): 0 certain, 1 uniform."""
    p = np.clip(np.asarray(probs, dtype=np.float64), 1e-12, 1.0)
    return -(p * np.log(p)).sum(axis=-1) / np.log(p.shape[-1])


def accuracy(truth: npt.ArrayLike, actions: npt.ArrayLike) -> float:
    """Fraction of samples whose action is the intended one."""
    truth, actions = np.asarray(truth), np.asarray(actions)
    return float((truth == actions).mean()) if truth.size else float("nan")


def interface_aware(measured: Ints, probs_by_previous: Floats, epsilon: float,
                    first_previous: int) -> tuple[Ints, Ints, Floats]:  # fmt: skip
    """Algorithm 1 over a sequence: executed actions, inferred actions and their H.

    `probs_by_previous[a, n]` is the model's output at sample n had action a been
    executed at n-1; `measured` is the standard map. Actions are class indices.
    """
    inferred_all = probs_by_previous.argmax(axis=-1)
    entropy_all = normalised_entropy(probs_by_previous)
    n = len(measured)
    executed = np.empty(n, dtype=np.int64)
    inferred = np.empty(n, dtype=np.int64)
    entropy = np.empty(n, dtype=np.float64)
    previous = first_previous
    for k in range(n):
        inferred[k] = inferred_all[previous, k]
        entropy[k] = entropy_all[previous, k]
        previous = int(inferred[k]) if entropy[k] < epsilon else int(measured[k])
        executed[k] = previous
    return executed, inferred, entropy


@dataclass(frozen=True)
class ConfidenceTable:
    """Counts per intended action (rows) of the four categories of `CATEGORIES`."""

    actions: tuple[str, ...]
    counts: Ints  # (actions, 4)

    def percent(self) -> Floats:
        """Row percentages: Table II."""
        rows = self.counts.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(rows > 0, 100.0 * self.counts / np.maximum(rows, 1), np.nan)

    def mean_percent(self) -> Floats:
        """The four percentages averaged over the actions present (each action weighs one)."""
        return np.nanmean(self.percent(), axis=0)

    def format(self) -> str:
        width = 12
        header = "intended".ljust(width) + "".join(c.rjust(19) for c in CATEGORIES) + "  samples"
        lines = [header]
        for action, row, n in zip(self.actions, self.percent(), self.counts.sum(axis=1),
                                  strict=True):  # fmt: skip
            lines.append(action.ljust(width) + "".join(f"{v:18.1f}%" for v in row) + f"{n:9d}")
        lines.append("mean".ljust(width) + "".join(f"{v:18.1f}%" for v in self.mean_percent()))
        return "\n".join(lines)


def confidence_table(truth: npt.ArrayLike, inferred: npt.ArrayLike, entropy: npt.ArrayLike,
                     epsilon: float, actions: Sequence[str]) -> ConfidenceTable:  # fmt: skip
    """Table II from labels, inferences and their normalised entropies (class indices)."""
    truth, inferred, entropy = np.asarray(truth), np.asarray(inferred), np.asarray(entropy)
    correct = truth == inferred
    confident = entropy < epsilon
    category = np.where(correct, np.where(confident, 0, 1), np.where(confident, 2, 3))
    counts = np.zeros((len(actions), len(CATEGORIES)), dtype=np.int64)
    np.add.at(counts, (truth, category), 1)
    return ConfidenceTable(tuple(actions), counts)


def plot(results: Sequence[tuple[str, float, float]], path: str | Path,
         title: str = "Interface-level command mapping accuracy") -> Path:  # fmt: skip
    """Fig. 7: standard-map and interface-aware accuracy side by side, one pair per user."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [r[0] for r in results]
    std = np.array([r[1] for r in results]) * 100
    ia = np.array([r[2] for r in results]) * 100
    x = np.arange(len(results))
    fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(results) + 2), 3.6), layout="constrained")
    ax.bar(x - 0.2, std, 0.4, label="Std-Map", color="#9e9e9e")
    ax.bar(x + 0.2, ia, 0.4, label="IA-Map", color="#3f51b5")
    ax.set_xticks(x, labels, rotation=45 if len(results) > 6 else 0, ha="right")
    ax.set_ylabel("mapping accuracy (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.legend(loc="lower right")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
