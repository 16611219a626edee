"""The interface-aware-map filter (Algorithm 1) on hand-made frames, with numpy-only models."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from assistio import registry
from assistio.errors import ConfigurationError
from assistio.filter import PipelineServices, StageContext
from assistio.filters.interface_aware_map import InterfaceAwareMap, InterfaceAwareMapConfig
from assistio.frame import Frame
from assistio.messages import InterfaceAction, InterfaceSample, SipPuff
from assistio.usermodel import modelfile
from assistio.usermodel.dataset import ACTIONS, OUTPUTS, WINDOW

S = SipPuff


def constant_model(path: Path, logits: list[float], hidden: int = 8) -> Path:
    """A model whose GRU is all zeros (h stays 0), so p = softmax(head bias) for any input."""
    shapes = modelfile.expected_shapes(hidden, 1)
    tensors = {name: np.zeros(shape, np.float32) for name, shape in shapes.items()}
    tensors["head.bias"] = np.array(logits, np.float32)
    meta = modelfile.describe(hidden=hidden, layers=1, dropout=0.0, epsilon=0.1, training={})
    return modelfile.save(path, modelfile.ModelFile(tensors, meta))


SURE_HARD_SIP = [12.0, 0.0, 0.0, 0.0]  # H ≈ 0.001
SURE_SOFT_SIP = [0.0, 12.0, 0.0, 0.0]
UNSURE = [0.0, 0.0, 0.0, 0.0]  # H = 1


def make_filter(model: Path, **options: object) -> InterfaceAwareMap:
    config = InterfaceAwareMapConfig(model=str(model), **options)
    stage = InterfaceAwareMap(config, name="ia")
    interface = SimpleNamespace(info=SimpleNamespace(channels=("pressure", "raw")))
    stage.setup(StageContext(120.0, None, interface, PipelineServices(model.parent)))
    return stage


def frame(seq: int, measured: SipPuff, pressure: float = 0.1) -> Frame:
    t = seq / 120.0
    return Frame(
        t=t,
        tick=seq,
        sample=InterfaceSample(t, seq, np.array([pressure, 0.0])),
        action=InterfaceAction(t, measured),
    )


def run(stage: InterfaceAwareMap, measured: list[SipPuff], pressure: float = 0.1) -> list[Frame]:
    frames = [frame(k, m, pressure) for k, m in enumerate(measured)]
    for f in frames:
        stage.step(f)
    return frames


def test_entry_point_and_ports() -> None:
    assert registry.load("filter", "interface-aware-map") is InterfaceAwareMap
    assert InterfaceAwareMap.reads == ("sample", "action")
    assert InterfaceAwareMap.writes == ("action",)


def test_replaces_when_confident_after_the_window_fills(tmp_path: Path) -> None:
    """An accidental hard spike during a soft sip stays a soft sip: no mode switch."""
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_SOFT_SIP))
    frames = run(stage, [S.HARD_SIP] * (WINDOW + 3), pressure=0.6)
    for f in frames[: WINDOW - 1]:  # no full window yet: the measured action passes
        assert f.action.label == S.HARD_SIP
        assert f.annotations["ia"] == {
            "measured": "hard-sip", "inferred": None, "H": None, "replaced": False
        }  # fmt: skip
    for f in frames[WINDOW - 1 :]:
        assert f.action.label == S.SOFT_SIP
        note = f.annotations["ia"]
        assert note["measured"] == "hard-sip" and note["inferred"] == "soft-sip"
        assert note["replaced"] is True and note["H"] < 0.1


@pytest.mark.parametrize(
    ("pressure", "measured", "switched"),
    [
        (0.1, S.SOFT_SIP, False),  # the start of a soft sip
        (-0.2, S.SOFT_PUFF, False),  # a release swinging through zero
        (-0.4, S.NULL, False),  # past soft, but on the puff side
        (0.4, S.NULL, True),  # past soft on the sip side: a weak hard sip
        (0.7, S.HARD_PUFF, True),  # a hard pulse: the model may take its side
    ],
)
def test_a_mode_switch_needs_the_breath_past_soft_on_its_side(
    tmp_path: Path, pressure: float, measured: SipPuff, switched: bool
) -> None:
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP))
    last = run(stage, [measured] * (WINDOW + 1), pressure=pressure)[-1]
    assert last.annotations["ia"]["inferred"] == "hard-sip" and last.annotations["ia"]["H"] < 0.1
    assert last.annotations["ia"]["replaced"] is switched
    assert last.action.label == (S.HARD_SIP if switched else measured)


def test_a_mode_switch_anywhere_as_in_the_paper(tmp_path: Path) -> None:
    model = constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP)
    stage = make_filter(model, switch_past_soft=False)
    last = run(stage, [S.SOFT_PUFF] * (WINDOW + 1), pressure=-0.2)[-1]
    assert last.action.label == S.HARD_SIP and last.annotations["ia"]["replaced"] is True


def test_keeps_the_measured_action_when_uncertain(tmp_path: Path) -> None:
    stage = make_filter(constant_model(tmp_path / "unsure.safetensors", UNSURE))
    frames = run(stage, [S.SOFT_PUFF] * (WINDOW + 2))
    last = frames[-1]
    assert last.action.label == S.SOFT_PUFF
    assert last.annotations["ia"]["replaced"] is False
    assert last.annotations["ia"]["H"] == pytest.approx(1.0)
    assert last.annotations["ia"]["inferred"] == OUTPUTS[0]


def test_never_replaces_a_measured_null(tmp_path: Path) -> None:
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP))
    frames = run(stage, [S.NULL] * (WINDOW + 2))
    assert all(f.action.label == S.NULL for f in frames)
    assert frames[-1].annotations["ia"]["inferred"] == "hard-sip"
    assert frames[-1].annotations["ia"]["replaced"] is False


def test_replaces_a_dead_band_null_when_confident(tmp_path: Path) -> None:
    """Past the soft band the person is pressing, not resting: the model may decide."""
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP))
    frames = [frame(k, S.NULL, pressure=0.4) for k in range(WINDOW + 2)]
    for f in frames:
        stage.step(f)
    assert frames[-1].action.label == S.HARD_SIP
    assert frames[-1].annotations["ia"]["replaced"] is True


def test_epsilon_override_and_relative_model_path(tmp_path: Path) -> None:
    constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP)
    stage = make_filter(tmp_path / "sure.safetensors", epsilon=1e-6)
    assert stage.epsilon == 1e-6
    relative = InterfaceAwareMap(InterfaceAwareMapConfig(model="sure.safetensors"), name="ia")
    interface = SimpleNamespace(info=SimpleNamespace(channels=("pressure",)))
    relative.setup(StageContext(120.0, None, interface, PipelineServices(tmp_path)))
    assert relative.epsilon == 0.1
    frames = run(stage, [S.SOFT_SIP] * (WINDOW + 1))
    assert frames[-1].action.label == S.SOFT_SIP  # H ≈ 0.001 is not below 1e-6


def test_only_new_samples_enter_the_window(tmp_path: Path) -> None:
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP))
    for tick in range(3 * WINDOW):  # the pipeline ticks faster than the 120 Hz samples
        f = frame(tick // 4, S.SOFT_SIP)
        stage.step(f)
        full = tick // 4 >= WINDOW - 1
        assert f.annotations["ia"]["replaced"] is full
    stage.reset()
    f = frame(0, S.SOFT_SIP)
    stage.step(f)
    assert f.annotations["ia"]["inferred"] is None


def test_feeds_back_its_command(tmp_path: Path) -> None:
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_SOFT_SIP))
    run(stage, [S.HARD_SIP] * (WINDOW + 1), pressure=0.6)
    assert ACTIONS[stage.previous_action] == "soft-sip"  # measured hard-sip, replaced


def test_a_kept_null_is_not_what_the_model_is_told(tmp_path: Path) -> None:
    # A soft hold that lapses to rest: the guard keeps the null for the robot, but the
    # model is told Algorithm 1's command (soft-sip), the previous action it was trained on.
    stage = make_filter(constant_model(tmp_path / "sure.safetensors", SURE_SOFT_SIP))
    frames = run(stage, [S.NULL] * (WINDOW + 2), pressure=0.0)
    assert frames[-1].action.label == S.NULL
    assert frames[-1].annotations["ia"] == {
        "measured": "null", "inferred": "soft-sip", "H": pytest.approx(0.0, abs=1e-3),
        "replaced": False,
    }  # fmt: skip
    assert ACTIONS[stage.previous_action] == "soft-sip"


def test_configuration_errors(tmp_path: Path) -> None:
    path = constant_model(tmp_path / "sure.safetensors", SURE_HARD_SIP)
    with pytest.raises(ConfigurationError, match="no channel 'breath'"):
        make_filter(path, channel="breath")
    with pytest.raises(modelfile.ModelFileError, match="no such model file"):
        make_filter(tmp_path / "missing.safetensors")
    with pytest.raises(ValueError):
        InterfaceAwareMapConfig(model=str(path), epsilon=0.0)
