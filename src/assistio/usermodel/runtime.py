"""Run-time inference of the user model in numpy: no torch at run time.

The GRU follows torch.nn.GRU exactly: r = σ(W_ir x + b_ir + W_hr h + b_hr),
z = σ(W_iz x + b_iz + W_hz h + b_hz), n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn)),
h' = (1 − z) ⊙ n + z ⊙ h. For speed each layer is one matmul per time step: the weights
of all gates and both biases are packed into one matrix that multiplies
[layer input, 1, h], with σ(a) = (1 + tanh(a/2))/2 folded in as factors of ½.

`Stream` serves the filter: it keeps one GRU run per window start (ten in flight) and
advances them all with each new sample, so a step costs 3 batched cells instead of a
30-cell recurrence, while every result is still that of the 10-sample window alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from assistio.usermodel import modelfile
from assistio.usermodel.dataset import (
    ACTION_SCALE,
    ACTIONS,
    FEATURES,
    FROM_OUTPUT,
    NULL,
    OUTPUTS,
    WINDOW,
)

DTYPE = np.float32
Array = npt.NDArray[np.floating[Any]]
#: ACTIONS indices of the hard actions, and each action's side: +1 sip, -1 puff, 0 null.
HARD = np.array([i for i, a in enumerate(ACTIONS) if a.startswith("hard")], np.int64)
SIDE = np.array([1 if a.endswith("sip") else -1 if a.endswith("puff") else 0 for a in ACTIONS])
#: Per ACTIONS index, whether it is hard: a lookup (np.isin costs ~20 µs a filter step).
IS_HARD = np.isin(np.arange(len(ACTIONS)), HARD)


def normalised_entropy(p: Array) -> Array:
    """Entropy of each row of p divided by log(K): the paper's H, in [0, 1]."""
    p = np.asarray(p, np.float64)
    return -(p * np.log(np.clip(p, 1e-12, None))).sum(-1) / math.log(p.shape[-1])


@dataclass(frozen=True)
class Decision:
    """Algorithm 1 for each row: the inferred action and its H, what Algorithm 1 commands,
    what passes the guards to the robot (executed), and whether that is the inferred one."""

    inferred: npt.NDArray[np.int64]  # ACTIONS index
    entropy: npt.NDArray[np.float64]
    executed: npt.NDArray[np.int64]  # ACTIONS index
    replaced: npt.NDArray[np.bool_]
    #: Algorithm 1's own command, before the guards: the inferred action where H < ε,
    #: else the measured one. The model's previous action at the next step (see `assist`).
    commanded: npt.NDArray[np.int64]  # ACTIONS index


def assist(probabilities: Array, measured: npt.ArrayLike, epsilon: float,
           keep_null: npt.ArrayLike | None = None,
           switch_side: npt.ArrayLike | None = None) -> Decision:  # fmt: skip
    """Command the inferred action where H < ε, else the measured one (Algorithm 1).

    A measured null is kept where `keep_null` (default: everywhere): the model has no
    null output, so it may correct an action but never create one from rest. A null in
    the standard map's dead band between soft and hard (`UserModel.keeps_null` is False)
    is not rest, the person is pressing past soft, so there the model may decide.

    With `switch_side` (+1 sip, -1 puff, 0 neither: `UserModel.switch_side`) an inferred
    hard action, a mode switch, is commanded only on the side where the breath is past
    the soft band. A switch made early on a pulse's rise gains a few samples; one made
    on the start of a soft command, or on a release swinging through zero, is the
    unintended mode switch the interface-aware map is there to prevent.

    The guards gate what reaches the robot, not what the model is told it commanded: the
    next step's previous action is `commanded`, Algorithm 1's choice before them. Fed the
    guarded action, the model would be told "null" through every lapse of a soft hold
    (kept at rest) and "soft" through the rise of every pulse (a switch not yet allowed),
    neither of which is the intended previous action it was trained on, and would lose
    track of what the person is doing exactly where the paper's map is meant to help.
    """
    p = np.atleast_2d(probabilities)
    measured = np.asarray(measured, np.int64).reshape(len(p))
    rest = measured == NULL
    if keep_null is not None:
        rest &= np.asarray(keep_null, bool).reshape(len(p))
    inferred = FROM_OUTPUT[np.argmax(p, axis=-1)]
    entropy = normalised_entropy(p)
    confident = entropy < epsilon
    replaced = confident & ~rest
    if switch_side is not None:
        side = np.asarray(switch_side, np.int64).reshape(len(p))
        replaced &= ~IS_HARD[inferred] | (SIDE[inferred] == side)
    return Decision(
        inferred=inferred,
        entropy=entropy,
        executed=np.where(replaced, inferred, measured),
        replaced=replaced,
        commanded=np.where(confident, inferred, measured),
    )


@dataclass(frozen=True)
class _Layout:
    """Where things sit in a row of the state buffer: [x, 1, h0, 1, h1, 1, h2]."""

    hidden: int
    layers: int

    @property
    def slot(self) -> int:
        return max(FEATURES, self.hidden)

    @property
    def width(self) -> int:
        return self.layers * (self.slot + 1) + self.slot

    def start(self, layer: int) -> int:
        """First column of layer's input [input, 1, own h]."""
        return layer * (self.slot + 1)

    def hidden_start(self, layer: int) -> int:
        return (layer + 1) * (self.slot + 1)


def _pack(w_ih: Array, w_hh: Array, b_ih: Array, b_hh: Array, layout: _Layout) -> Array:
    """One (2·slot + 1, 4H) matrix: columns [½(r, z) preact | n input + ½·r part | ½·r part]."""
    h, slot = layout.hidden, layout.slot
    g = np.zeros((2 * slot + 1, 4 * h), np.float64)
    w_ih, w_hh = np.asarray(w_ih, np.float64), np.asarray(w_hh, np.float64)
    b_ih, b_hh = np.asarray(b_ih, np.float64), np.asarray(b_hh, np.float64)
    x_rows, one, h_rows = slice(0, w_ih.shape[1]), slot, slice(slot + 1, slot + 1 + h)
    g[x_rows, : 2 * h] = 0.5 * w_ih[: 2 * h].T
    g[one, : 2 * h] = 0.5 * (b_ih[: 2 * h] + b_hh[: 2 * h])
    g[h_rows, : 2 * h] = 0.5 * w_hh[: 2 * h].T
    g[x_rows, 2 * h : 3 * h] = w_ih[2 * h :].T
    g[one, 2 * h : 3 * h] = b_ih[2 * h :] + 0.5 * b_hh[2 * h :]
    g[h_rows, 2 * h : 3 * h] = 0.5 * w_hh[2 * h :].T
    g[one, 3 * h :] = 0.5 * b_hh[2 * h :]
    g[h_rows, 3 * h :] = 0.5 * w_hh[2 * h :].T
    return g.astype(DTYPE)


class UserModel:
    """A loaded user model: batched window inference and a streaming engine for the filter."""

    def __init__(self, model: modelfile.ModelFile) -> None:
        self.meta = model.meta
        self.epsilon = model.epsilon
        self.dead_band = model.dead_band
        self.layout = _Layout(model.hidden, model.layers)
        t = model.tensors
        self._gates = [
            _pack(t[f"gru.weight_ih_l{k}"], t[f"gru.weight_hh_l{k}"], t[f"gru.bias_ih_l{k}"],
                  t[f"gru.bias_hh_l{k}"], self.layout)
            for k in range(self.layout.layers)
        ]  # fmt: skip
        self._head_w = np.ascontiguousarray(t["head.weight"].T, DTYPE)
        self._head_b = np.asarray(t["head.bias"], DTYPE)

    @classmethod
    def load(cls, path: str | Path) -> UserModel:
        return cls(modelfile.load(path))

    def predict(self, pressure: Array, previous: npt.ArrayLike, chunk: int = 4096) -> Array:
        """Probabilities (M, 4) over `OUTPUTS` for windows (M, 10) and previous actions (M,)."""
        pressure = np.asarray(pressure, DTYPE).reshape(-1, WINDOW)
        previous = np.broadcast_to(np.asarray(previous, np.int64), (len(pressure),))
        out = np.empty((len(pressure), len(OUTPUTS)), np.float64)
        for lo in range(0, len(pressure), chunk):
            rows = slice(lo, lo + chunk)
            engine = _Engine(self, len(pressure[rows]))
            engine.set_previous(previous[rows])
            for step in range(WINDOW):
                engine.advance(pressure[rows, step])
            out[rows] = engine.probabilities(slice(None))
        return out

    def stream(self) -> Stream:
        return Stream(self)

    def keeps_null(self, pressure: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Where a measured null must pass: |ρ| not beyond the soft band (see `assist`)."""
        return np.abs(np.asarray(pressure, np.float64)) <= self.dead_band

    def switch_side(self, pressure: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """The side a mode switch may be commanded on: ρ's sign past the soft band, else 0."""
        pressure = np.asarray(pressure, np.float64)
        return np.where(np.abs(pressure) > self.dead_band, np.sign(pressure), 0).astype(np.int64)


class _Engine:
    """Preallocated buffers for `rows` GRU runs advanced in lockstep."""

    def __init__(self, model: UserModel, rows: int) -> None:
        self.model = model
        lay = model.layout
        self.state = np.zeros((rows, lay.width), DTYPE)
        self._ones = [lay.start(k) + lay.slot for k in range(lay.layers)]
        self.state[:, self._ones] = 1.0
        h, span = lay.hidden, 2 * lay.slot + 1
        self._inputs = [
            self.state[:, lay.start(k) : lay.start(k) + span] for k in range(lay.layers)
        ]
        self._hidden = [
            self.state[:, lay.hidden_start(k) : lay.hidden_start(k) + h] for k in range(lay.layers)
        ]
        self._out = np.empty((rows, 4 * h), DTYPE)
        self._rz = self._out[:, : 2 * h]
        self._tr, self._tz = self._out[:, :h], self._out[:, h : 2 * h]
        self._c, self._q = self._out[:, 2 * h : 3 * h], self._out[:, 3 * h :]
        self._n = np.empty((rows, h), DTYPE)
        self._d = np.empty((rows, h), DTYPE)

    def set_previous(self, previous: npt.ArrayLike) -> None:
        """Tile the previous action (ACTIONS index, one or one per row) on every input."""
        self.state[:, 1:FEATURES] = 0.0
        rows = np.arange(len(self.state))
        self.state[rows, 1 + np.asarray(previous, np.int64)] = ACTION_SCALE

    def clear(self, row: int) -> None:
        """Start run `row` afresh (h = 0 in every layer)."""
        self.state[row, self.model.layout.hidden_start(0) :] = 0.0
        self.state[row, self._ones[1:]] = 1.0

    def advance(self, pressure: float | Array) -> None:
        """One time step of every run, through all layers, with this pressure sample."""
        self.state[:, 0] = pressure
        out, n, d = self._out, self._n, self._d
        for gates, u, h in zip(self.model._gates, self._inputs, self._hidden, strict=True):
            np.matmul(u, gates, out=out)
            np.tanh(self._rz, out=self._rz)  # tanh(a/2): σ(a) = (1 + tanh(a/2)) / 2
            np.multiply(self._tr, self._q, out=n)
            n += self._c
            np.tanh(n, out=n)
            np.subtract(h, n, out=d)  # h' = n + z(h - n) = ((h + n) + tanh(a_z/2)(h - n)) / 2
            d *= self._tz
            h += n
            h += d
            h *= 0.5

    def probabilities(self, rows: slice) -> Array:
        logits = self._hidden[-1][rows] @ self.model._head_w + self.model._head_b
        logits = np.asarray(logits, np.float64)
        e = np.exp(logits - logits.max(axis=-1, keepdims=True))
        return e / e.sum(axis=-1, keepdims=True)


class Stream:
    """Inference on a live 120 Hz stream: push each sample with the previous command.

    Ten GRU runs are in flight, one per window start; each new sample advances all of them
    and completes the oldest. They were fed the previous action of the last push, so when
    it changes they are rebuilt from the stored samples (a full window's work, but only
    when the previous command changes). Results are those of `UserModel.predict`.
    """

    def __init__(self, model: UserModel) -> None:
        self.model = model
        self._engine = _Engine(model, WINDOW)
        self._recent = np.zeros(WINDOW, DTYPE)  # ring of the last samples, by count
        self.reset()

    def reset(self) -> None:
        self._count = 0
        self._previous = -1

    @property
    def ready(self) -> bool:
        """True once a whole window has been pushed."""
        return self._count >= WINDOW

    def window(self) -> Array:
        """The last `WINDOW` samples, oldest first."""
        k = self._count
        return self._recent[(np.arange(k - WINDOW, k)) % WINDOW]

    def push(self, pressure: float, previous: int) -> Array | None:
        """Add a sample; p (4,) of the window ending at it, or None until the window fills."""
        if previous != self._previous:
            self._rebuild(previous)
        self._step(pressure)
        if self._count < WINDOW:
            return None
        done = self._count % WINDOW  # the run that started WINDOW samples ago
        return self._engine.probabilities(slice(done, done + 1))[0]

    def _step(self, pressure: float) -> None:
        k = self._count
        self._engine.clear(k % WINDOW)
        self._engine.advance(pressure)
        self._recent[k % WINDOW] = pressure
        self._count = k + 1

    def _rebuild(self, previous: int) -> None:
        self._previous = previous
        self._engine.set_previous(previous)
        k = self._count
        replay = [float(self._recent[i % WINDOW]) for i in range(max(0, k - WINDOW + 1), k)]
        self._count = max(0, k - WINDOW + 1)
        for pressure in replay:
            self._step(pressure)
