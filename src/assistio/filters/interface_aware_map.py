"""`interface-aware-map`: the learned user model corrects the measured action (Algorithm 1).

From the last 10 pressure samples (120 Hz) and the action Algorithm 1 commanded last,
the user model infers the intended action and its normalised entropy H. When H < ε the
inferred action is commanded, otherwise the measured one from the upstream
`threshold-map`. Two guards then gate what reaches the robot: a measured null passes
unless it lies in the dead band past soft, and a mode switch needs the breath past soft
on its side (see `usermodel.runtime.assist`, also for why the model is fed the command
from before the guards).
Inference is numpy (`usermodel.runtime`): torch is needed only to train.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from assistio.errors import ConfigurationError
from assistio.filter import Filter, StageContext
from assistio.frame import Frame
from assistio.messages import InterfaceAction
from assistio.plugin import PluginConfig
from assistio.usermodel.dataset import ACTIONS, NULL
from assistio.usermodel.runtime import Stream, UserModel, assist


class InterfaceAwareMapConfig(PluginConfig):
    #: The model file from `assistio train`: absolute, or relative to the pipeline file.
    model: str
    #: The interface channel holding the normalised pressure: its name or its index.
    channel: str | int = "pressure"
    #: Entropy threshold; default: the ε the model was trained for.
    epsilon: Annotated[float, Field(gt=0, le=1)] | None = None
    #: Command an inferred hard action (a mode switch) only where the breath is past the
    #: soft band on its side; false: wherever the model is sure, as in the paper.
    switch_past_soft: bool = True


class InterfaceAwareMap(Filter):
    """Replaces the measured sip/puff action by the inferred one when the model is sure."""

    Config = InterfaceAwareMapConfig
    reads = ("sample", "action")
    writes = ("action",)

    def __init__(self, config: InterfaceAwareMapConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self._model: UserModel | None = None
        self._stream: Stream | None = None
        self._index = 0
        self.epsilon = 0.0
        self.reset()

    @property
    def previous_action(self) -> int:
        """The `ACTIONS` index the model is given as the previous action of the next window:
        Algorithm 1's last command, before the guards."""
        return self._commanded

    def setup(self, context: StageContext) -> None:
        config: InterfaceAwareMapConfig = self.config  # type: ignore[assignment]
        path = context.services.resolve(config.model)
        self._model = UserModel.load(path)
        self._stream = self._model.stream()
        self.epsilon = config.epsilon if config.epsilon is not None else self._model.epsilon
        self._index = _channel_index(self.name, config.channel, context)

    def reset(self) -> None:
        if self._stream is not None:
            self._stream.reset()
        self._seq: int | None = None
        self._commanded = NULL  # the model's previous action
        self._p: np.ndarray | None = None
        self._pressure = 0.0

    def step(self, frame: Frame) -> None:
        if self._stream is None:
            raise ConfigurationError(f"{self.name}: step() before setup()")
        sample, measured = frame.sample, frame.action
        if sample is not None and (self._seq is None or sample.seq > self._seq):
            self._seq = sample.seq
            self._pressure = float(sample.channels[self._index])
            self._p = self._stream.push(self._pressure, self._commanded)
        if measured is None:
            return
        m = ACTIONS.index(str(measured.label))
        if self._p is None:  # the first window is not full yet
            self._commanded = m
            frame.annotate(self.name, measured=ACTIONS[m], inferred=None, H=None, replaced=False)
            return
        assert self._model is not None
        config: InterfaceAwareMapConfig = self.config  # type: ignore[assignment]
        side = self._model.switch_side(self._pressure) if config.switch_past_soft else None
        decision = assist(self._p, m, self.epsilon, self._model.keeps_null(self._pressure), side)
        self._commanded = int(decision.commanded[0])
        if decision.replaced[0]:
            frame.action = InterfaceAction(measured.t, ACTIONS[int(decision.executed[0])])
        frame.annotate(
            self.name,
            measured=ACTIONS[m],
            inferred=ACTIONS[int(decision.inferred[0])],
            H=float(decision.entropy[0]),
            replaced=bool(decision.replaced[0]),
        )


def _channel_index(name: str, channel: str | int, context: StageContext) -> int:
    channels = tuple(context.interface.info.channels)  # type: ignore[attr-defined]
    if isinstance(channel, int):
        if not 0 <= channel < len(channels):
            raise ConfigurationError(f"{name}: channel {channel} out of range")
        return channel
    if channel not in channels:
        raise ConfigurationError(
            f"{name}: the interface has no channel {channel!r} (it has: {', '.join(channels)})"
        )
    return channels.index(channel)
