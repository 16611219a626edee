"""Accumulates the samples of a collection session into the columns of the file.

Growing numpy buffers, not Python lists, since a session is ~50 000 samples and
the simulated studies record dozens of sessions.

The `intended` column is the ground truth the model learns: the prompt shown for a
real user, the simulated person's own label (which follows their reaction) for a
simulated one. So that the prompts survive either way, the metadata also lists every
prompt shown, its action and its time span (`meta["prompts"]`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from assistio.collection.schedule import ACTIONS
from assistio.collection.task import Tick
from assistio.messages import SipPuff

if TYPE_CHECKING:
    from assistio.usermodel.dataset import Collection

_INDEX = {action: i for i, action in enumerate(ACTIONS)}
_COLUMNS: dict[str, type[np.generic]] = {
    "pressure": np.float32,
    "t": np.float64,
    "intended": np.int8,
    "prompt": np.int16,
    "phase": np.int8,
}


class Recorder:
    """One row per sample: time, normalised pressure, intended action, prompt, phase."""

    def __init__(self, capacity: int = 65_536) -> None:
        self._n = 0
        self._columns = {k: np.empty(capacity, dtype=v) for k, v in _COLUMNS.items()}
        self._prompts: list[dict[str, Any]] = []

    def __len__(self) -> int:
        return self._n

    def add(self, t: float, pressure: float, tick: Tick, intended: SipPuff | None = None) -> None:
        """Record one sample; `intended` defaults to the prompt shown (a real user)."""
        if self._n == len(self._columns["t"]):
            for key, column in self._columns.items():
                self._columns[key] = np.concatenate([column, np.empty_like(column)])
        n, c = self._n, self._columns
        c["t"][n] = t
        c["pressure"][n] = pressure
        c["intended"][n] = _INDEX[tick.shown if intended is None else SipPuff(intended)]
        c["prompt"][n] = tick.prompt
        c["phase"][n] = int(tick.phase)
        self._n += 1
        self._note_prompt(t, tick)

    def _note_prompt(self, t: float, tick: Tick) -> None:
        if tick.prompt < 0:
            return
        if not self._prompts or self._prompts[-1]["index"] != tick.prompt:
            self._prompts.append({"index": tick.prompt, "action": str(tick.shown),
                                  "phase": int(tick.phase), "start": t, "end": t})  # fmt: skip
        self._prompts[-1]["end"] = t

    def prompts(self) -> list[dict[str, Any]]:
        """Each prompt shown: index, action, phase and first/last sample time (s, file time)."""
        t0 = float(self._columns["t"][0]) if self._n else 0.0
        return [{**p, "start": round(p["start"] - t0, 6), "end": round(p["end"] - t0, 6)}
                for p in self._prompts]  # fmt: skip

    def arrays(self) -> dict[str, npt.NDArray[Any]]:
        """The columns of the file, times from the first sample."""
        out = {k: v[: self._n].copy() for k, v in self._columns.items()}
        if self._n:
            out["t"] -= out["t"][0]
        return out

    def collection(self, meta: dict[str, Any]) -> Collection:
        """The session as the dataset module's `Collection`, which owns the format."""
        from assistio.usermodel.dataset import Collection

        return Collection(**self.arrays(), meta={"prompts": self.prompts(), **meta})

    def save(self, path: str | Path, meta: dict[str, Any]) -> Path:
        """Write the collection file."""
        from assistio.usermodel.dataset import save_collection

        return save_collection(path, self.collection(meta))
