"""The scripted interface plays its steps on time, holds or ramps, and loops."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from assistio.errors import LifecycleError
from assistio_sims.scripted import ScriptedConfig, ScriptedInterface


def make(**options: object) -> ScriptedInterface:
    steps = [
        {"t": 0.0, "channels": [0.0, 1.0]},
        {"t": 1.0, "channels": [1.0, -1.0], "buttons": [True]},
        {"t": 2.0, "channels": [0.0, 0.0]},
    ]
    return ScriptedInterface(ScriptedConfig(steps=steps, **options))  # type: ignore[arg-type]


def test_hold_and_linear_interpolation() -> None:
    held = make()
    assert held.values_at(0.5)[0].tolist() == [0.0, 1.0]
    values, buttons = held.values_at(1.5)
    assert values.tolist() == [1.0, -1.0] and buttons == (True,)
    assert held.values_at(10.0)[0].tolist() == [0.0, 0.0]  # holds the last step
    ramp = make(interpolate="linear")
    assert ramp.values_at(0.25)[0] == pytest.approx([0.25, 0.5])


def test_looping_replays_from_the_start() -> None:
    looped = make(loop=True, loop_gap=1.0)  # period 3 s
    assert looped.values_at(3.5)[0].tolist() == looped.values_at(0.5)[0].tolist()
    assert looped.values_at(4.5)[0].tolist() == [1.0, -1.0]


def test_read_needs_configure_and_counts_samples() -> None:
    iface = make()
    with pytest.raises(LifecycleError):
        iface.read()
    iface.configure()
    iface.activate()
    a, b = iface.read(), iface.read()
    assert (a.seq, b.seq) == (1, 2) and b.t >= a.t
    assert a.channels.tolist() == [0.0, 1.0]
    assert iface.info.channels == ("ch0", "ch1") and iface.info.rate_hz == 1000.0
    iface.close()
    iface.close()


@pytest.mark.parametrize(
    "steps",
    [
        [],
        [{"t": 0.0, "channels": [1.0]}, {"t": 1.0, "channels": [1.0, 2.0]}],
        [{"t": 1.0, "channels": [1.0]}, {"t": 0.5, "channels": [1.0]}],
        [{"t": -1.0, "channels": [1.0]}],
        [{"t": 0.0, "channels": [1.0], "colour": "red"}],
    ],
)
def test_bad_scripts_are_rejected(steps: list) -> None:
    with pytest.raises(ValidationError):
        ScriptedConfig(steps=steps)


def test_channel_names_must_match() -> None:
    with pytest.raises(ValidationError):
        ScriptedConfig(steps=[{"t": 0, "channels": [1.0]}], channel_names=["a", "b"])
    ok = ScriptedConfig(steps=[{"t": 0, "channels": [1.0]}], channel_names=["a"])
    assert ScriptedInterface(ok).info.channels == ("a",)
    assert np.isfinite(ok.rate_hz)
