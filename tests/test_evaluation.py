"""Offline evaluation of user models: Table II, Algorithm 1 along a sequence, Fig. 7, CLI.

The logic is tested on hand-made probabilities; the end-to-end tests train a tiny real
model on a short simulated session (marked slow).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from assistio.usermodel.dataset import ACTIONS, OUTPUTS, TO_OUTPUT
from assistio.usermodel.evaluation import (
    CATEGORIES,
    accuracy,
    confidence_table,
    evaluate,
    held_out,
    plot,
    run_sequence,
)
from assistio.usermodel.runtime import UserModel, assist

A = {name: i for i, name in enumerate(ACTIONS)}
EPS = 0.1
SURE = {o: np.eye(4)[i] * 0.996 + 0.001 for i, o in enumerate(OUTPUTS)}  # H ~ 0.03
UNSURE = np.full(4, 0.25)  # H = 1


def test_table_ii_counts_each_category_per_intended_action() -> None:
    # OUTPUTS indices: 0 hard-sip, 1 soft-sip, 2 soft-puff, 3 hard-puff.
    truth = [0, 0, 0, 0, 1, 1, 3, 3, 3, 3]
    inferred = [0, 0, 1, 1, 1, 1, 3, 0, 3, 3]
    entropy = [0.01, 0.5, 0.02, 0.9, 0.0, 0.05, 0.3, 0.09, 0.1, 0.01]
    table = confidence_table(truth, inferred, entropy, EPS)
    assert table.actions == OUTPUTS
    np.testing.assert_array_equal(
        table.counts, [[1, 1, 1, 1], [2, 0, 0, 0], [0, 0, 0, 0], [1, 2, 1, 0]]
    )  # H == epsilon is uncertain (H < epsilon is confident)
    percent = table.percent()
    np.testing.assert_allclose(percent[0], [25, 25, 25, 25])
    np.testing.assert_allclose(percent[3], [25, 50, 25, 0])
    assert np.isnan(percent[2]).all()  # no soft-puff prompts: no row, not zeros
    # The mean over actions weighs each present action once, as the paper's averages.
    np.testing.assert_allclose(table.mean_percent(), [50, 25, 50 / 3, 25 / 3])
    text = table.format()
    assert all(c in text for c in CATEGORIES) and "hard-puff" in text and "nan%" in text


def test_accuracy_is_the_share_of_intended_actions() -> None:
    assert accuracy([1, 2, 3, 4], [1, 2, 0, 4]) == 0.75
    assert np.isnan(accuracy([], []))


def by_previous(model: dict[int, list[np.ndarray]], default: list[np.ndarray]) -> np.ndarray:
    """(5, n, 4) probabilities: `model[a]` had action a been commanded before, else default."""
    return np.stack([np.stack(model.get(a, default)) for a in range(len(ACTIONS))])


def test_algorithm_1_feeds_back_its_command() -> None:
    # A soft sip that overshoots into hard for two samples. The model knows the overshoot
    # only once soft-sip was commanded; after anything else it is unsure.
    measured = np.array([A["soft-sip"], A["hard-sip"], A["hard-sip"], A["soft-sip"]])
    n = len(measured)
    probs = by_previous({A["soft-sip"]: [SURE["soft-sip"]] * n}, [UNSURE] * n)
    decisions = [assist(probs[a], measured, EPS) for a in range(len(ACTIONS))]
    start = np.zeros(n, bool)
    start[0] = True
    null_before = np.full(n, A["null"])
    ran = run_sequence(decisions, start, null_before)
    # 0: after null, unsure: the measured soft-sip is executed; 1, 2: after soft-sip, sure:
    # the hard-sip is replaced; 3: the model decides (and agrees with the measurement).
    np.testing.assert_array_equal(ran.executed, [A["soft-sip"]] * 4)
    np.testing.assert_array_equal(ran.replaced, [False, True, True, True])
    assert ran.entropy[0] == pytest.approx(1.0) and ran.entropy[1] < EPS
    # A restart (e.g. after a break) forgets the command: sample 2 is after null.
    start[2] = True
    again = run_sequence(decisions, start, null_before)
    np.testing.assert_array_equal(
        again.executed, [A["soft-sip"], A["soft-sip"], A["hard-sip"], A["soft-sip"]]
    )
    # Fed the intended previous action instead, the map would look better than it is.
    intended = [assist(probs[A["soft-sip"]], measured, EPS)] * len(ACTIONS)
    assert run_sequence(intended, start, np.full(n, A["soft-sip"])).replaced.all()


def test_a_confident_mistake_locks_in_and_a_measured_null_is_kept() -> None:
    # After soft-sip the model is sure of soft-sip whatever happens: a hard sip prompted
    # after a soft one is replaced, wrongly and confidently. The rest in between is kept
    # null for the robot, but the model, sure of soft-sip there too, is told it commanded
    # soft-sip: only a model unsure at rest lets go (training shows it rest windows).
    measured = np.array([A["soft-sip"], A["hard-sip"], A["hard-sip"], A["null"], A["hard-sip"]])
    truth = np.array([A["soft-sip"], A["hard-sip"], A["hard-sip"], A["null"], A["hard-sip"]])
    n = len(measured)
    probs = by_previous(
        {A["soft-sip"]: [SURE["soft-sip"]] * n, A["null"]: [SURE["hard-sip"]] * n},
        [UNSURE] * n,
    )
    decisions = [assist(probs[a], measured, EPS) for a in range(len(ACTIONS))]
    start = np.zeros(n, bool)
    start[0] = True
    ran = run_sequence(decisions, start, np.full(n, A["soft-sip"]))
    np.testing.assert_array_equal(
        ran.executed, [A["soft-sip"], A["soft-sip"], A["soft-sip"], A["null"], A["soft-sip"]]
    )
    assert accuracy(truth, ran.executed) == 0.4 and accuracy(truth, measured) == 1.0
    prompted = TO_OUTPUT[truth] >= 0
    table = confidence_table(
        TO_OUTPUT[truth[prompted]], TO_OUTPUT[ran.inferred[prompted]], ran.entropy[prompted], EPS
    )
    hard, soft = OUTPUTS.index("hard-sip"), OUTPUTS.index("soft-sip")
    np.testing.assert_array_equal(table.counts[hard], [0, 0, 3, 0])  # 3 wrong-confident
    np.testing.assert_array_equal(table.counts[soft], [1, 0, 0, 0])


HIDDEN = 4  # of the hand-made one-layer models below


def _hand_made(edits: dict[str, tuple[tuple[int, int], float]] | None = None) -> UserModel:
    """A one-layer user model with zero weights, a soft-sip bias and these entries set:
    sure of soft-sip whatever it is shown, unless `edits` make it otherwise."""
    from assistio.usermodel import modelfile

    shapes = modelfile.expected_shapes(HIDDEN, 1)
    tensors = {name: np.zeros(shape, np.float32) for name, shape in shapes.items()}
    tensors["head.bias"] = np.array([0.0, 12.0, 0.0, 0.0], np.float32)  # sure: soft-sip
    for name, (index, value) in (edits or {}).items():
        tensors[name][index] = value
    meta = modelfile.describe(hidden=HIDDEN, layers=1, dropout=0.0, epsilon=0.1, training={})
    return UserModel(modelfile.ModelFile(tensors, meta))


def _copies_hard_sip_context() -> UserModel:
    """Says hard-sip when told the previous action was hard-sip, soft-sip otherwise,
    whatever the pressure: a model that copies its context."""
    return _hand_made({
        "gru.weight_ih_l0": ((2 * HIDDEN, 1 + A["hard-sip"]), 5.0),  # n gate <- context
        "head.weight": ((OUTPUTS.index("hard-sip"), 0), 20.0),
    })  # fmt: skip


def test_closed_loop_reports_the_fed_back_action() -> None:
    """`closed_loop` gives each window the action commanded before it, as the filter does."""
    from assistio.usermodel.dataset import WINDOW, Windows
    from assistio.usermodel.evaluation import closed_loop

    model = _hand_made()
    last = np.array([0.1, 0.4, 0.0, 0.0, -0.1], np.float32)  # soft, dead band, rest x2, soft
    measured = np.array([A["soft-sip"], A["null"], A["null"], A["null"], A["soft-puff"]], np.int8)
    windows = Windows(
        pressure=np.repeat(last[:, None], WINDOW, axis=1),
        previous=measured, previous_measured=np.array([A["null"]] * 4 + [A["hard-sip"]], np.int8),
        target=measured, measured=measured, end=np.array([20, 21, 22, 23, 40]),
    )  # fmt: skip
    ran, previous = closed_loop(model, windows)
    # The dead-band null is replaced, the nulls at rest kept for the robot, but the model
    # is fed soft-sip after them, Algorithm 1's command; the last window starts a new
    # stretch (a break) and is fed the standard map's previous action.
    executed, fed = [ACTIONS[a] for a in ran.executed], [ACTIONS[a] for a in previous]
    assert executed == ["soft-sip", "soft-sip", "null", "null", "soft-sip"]
    assert [ACTIONS[a] for a in ran.commanded] == ["soft-sip"] * 5
    assert fed == ["null", "soft-sip", "soft-sip", "soft-sip", "hard-sip"]


def test_open_loop_scores_each_window_with_the_previous_action_it_is_given() -> None:
    """The paper's protocol: each window alone with its intended previous action; fed its
    own commands instead, the same model keeps the context it starts with."""
    from assistio.usermodel.dataset import WINDOW, Windows
    from assistio.usermodel.evaluation import closed_loop, open_loop

    model = _copies_hard_sip_context()
    # The hold of a hard sip, then a soft sip held: the pressure is past hard, then soft.
    last = np.array([0.8, 0.8, 0.1, 0.1, 0.1], np.float32)
    target = np.array([A["hard-sip"]] * 2 + [A["soft-sip"]] * 3, np.int8)
    measured = np.array([A["hard-sip"]] * 2 + [A["soft-sip"]] * 3, np.int8)
    previous = np.array([A["hard-sip"]] * 3 + [A["soft-sip"]] * 2)
    windows = Windows(
        pressure=np.repeat(last[:, None], WINDOW, axis=1), previous=previous.astype(np.int8),
        previous_measured=previous.astype(np.int8), target=target, measured=measured,
        end=np.arange(20, 25),
    )  # fmt: skip
    ran = open_loop(model, windows, windows.previous)
    names = [ACTIONS[a] for a in ran.inferred]
    assert names == ["hard-sip"] * 3 + ["soft-sip"] * 2
    assert ran.entropy.max() < 0.1  # sure of all of them
    # The switch guard holds in open loop too: hard-sip on soft pressure is not executed.
    assert [ACTIONS[a] for a in ran.executed] == ["hard-sip"] * 2 + ["soft-sip"] * 3
    assert ACTIONS[ran.commanded[2]] == "hard-sip"
    # Fed back, the hard-sip context it commands sticks for good.
    fed = closed_loop(model, windows)[0]
    assert [ACTIONS[a] for a in fed.inferred] == ["hard-sip"] * 5

    paper = evaluate(model, windows, previous=windows.previous)
    deployed = evaluate(model, windows)
    assert paper.open_loop and not deployed.open_loop
    assert "open loop, the paper's test protocol" in paper.format()
    assert "fed its own commands" in deployed.format()
    # Means over hard-sip (2 windows) and soft-sip (3): one soft-sip window is wrong and
    # confident in open loop (its context is the hard sip), all three fed back.
    assert paper.correct_confident == pytest.approx((100 + 200 / 3) / 2)
    assert paper.wrong_confident == pytest.approx((0 + 100 / 3) / 2)
    assert deployed.wrong_confident == pytest.approx(50.0)
    with pytest.raises(ValueError):
        open_loop(model, windows, np.zeros(3, np.int64))


def test_the_plot_is_a_png_with_a_bar_pair_per_user(tmp_path: Path) -> None:
    path = plot([("mild-0", 0.8, 0.95), ("severe-0", 0.6, 0.9)], tmp_path / "fig7.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


# End to end, with a tiny real model --------------------------------------------------------


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A short simulated session (file), another session of the same person, and a model."""
    pytest.importorskip("torch")
    from assistio.collection import TaskSettings
    from assistio.usermodel import modelfile
    from assistio.usermodel.training import TrainingConfig, train
    from assistio_sims.operators.collection_user import save_session, simulated_session

    settings = TaskSettings(sets=8, familiarisation_s=0.0, break_s=5.0)
    folder = tmp_path_factory.mktemp("evaluation")
    first = save_session(folder / "s0.npz", "moderate", 3, session=0, settings=settings)
    second = save_session(folder / "s1.npz", "moderate", 3, session=1, settings=settings)
    config = dataclasses.replace(TrainingConfig(), hidden=12, layers=1, epochs=3, lr=3e-3,
                                 rounds=1, round_epochs=1)  # fmt: skip
    result = train(simulated_session("moderate", 3, 0, settings), config)
    model = modelfile.save(folder / "model.safetensors", result.model)
    return first, second, model


@pytest.mark.slow
def test_evaluate_scores_both_maps_on_held_out_windows(tiny: tuple[Path, Path, Path]) -> None:
    from assistio.usermodel.dataset import build_windows, load_collection
    from assistio.usermodel.runtime import UserModel

    first, second, path = tiny
    model = UserModel.load(path)
    windows = build_windows(load_collection(second))
    result = evaluate(model, windows)
    assert result.windows == len(windows)
    assert result.standard == pytest.approx(float(np.mean(windows.target == windows.measured)))
    assert result.table.counts.sum() == int(np.sum(windows.target != A["null"]))
    assert 0 <= result.replaced <= 1 and 0 <= result.interface_aware <= 1
    # Nothing replaced at epsilon 0: the IA map is then the standard map.
    never = evaluate(model, windows, epsilon=1e-12)
    assert never.replaced == 0 and never.interface_aware == never.standard
    assert never.correct_confident == 0 and never.wrong_confident == 0
    tail = held_out(build_windows(load_collection(first)))
    assert 0.15 < len(tail) / len(build_windows(load_collection(first))) < 0.21


@pytest.mark.slow
def test_the_evaluate_command_prints_table_ii_and_writes_the_plot(
    tiny: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    first, second, model = tiny
    png = tmp_path / "fig7.png"

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "assistio.cli", "evaluate", *args],
                              capture_output=True, text=True, timeout=120)  # fmt: skip

    result = run(str(model), str(second), "--whole", "--plot", str(png))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "standard map" in out and "interface-aware map" in out and "every window" in out
    assert all(a in out for a in OUTPUTS) and "wrong-confident" in out
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "fed its own commands" in out
    paper = run(str(model), str(second), "--whole", "--paper-protocol")
    assert paper.returncode == 0 and "the paper's test protocol" in paper.stdout
    tail = run(str(model), str(first))
    assert tail.returncode == 0 and "last 20 %" in tail.stdout
    wrong = run(str(second), str(first))  # a collection is not a model
    assert wrong.returncode == 1 and wrong.stderr.count("\n") == 1


@pytest.mark.slow
def test_ia_eval_quick_prints_the_per_user_table() -> None:
    """Two users trained at once: each is reported as it finishes, the table in order."""
    result = subprocess.run(
        [sys.executable, "-m", "assistio_sims.cli", "ia-eval", "--quick", "--seeds", "2",
         "--severity", "mild", "--epochs", "1", "--jobs", "2"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "std acc" in out and "IA acc" in out and "wrong-conf" in out and "(changed)" in out
    assert out.count("PASS") + out.count("FAIL") == 3 and "all       mean" in out
    assert "paper (Table II, 8 participants" in out and "corr-conf 98.9%" in out
    assert "  mild seed 0: std" in out and "  mild seed 1: std" in out and "trained in" in out
    rows = [line.split()[:2] for line in out.splitlines() if line.startswith("mild ")]
    assert rows[:2] == [["mild", "0"], ["mild", "1"]] and rows[2] == ["mild", "mean"]


@pytest.mark.slow
def test_ia_eval_paper_protocol_reports_the_same_models_fed_back() -> None:
    """Trained and scored the paper's way, each user also gets the deployed evaluation."""
    pytest.importorskip("torch")
    from assistio_sims import ia_eval

    settings = ia_eval.QUICK_SETTINGS
    model = {**ia_eval.QUICK_MODEL, "epochs": 1}
    result = ia_eval.evaluate_person("mild", 0, settings, model, "paper")
    assert result.evaluation.open_loop and result.deployed is not None
    assert not result.deployed.open_loop
    assert result.deployed.standard == result.evaluation.standard  # the same test windows
    report = ia_eval.format_report([result])
    assert "paper protocol" in report and "fed their own commands" in report
    assert report.count("PASS") + report.count("FAIL") == 3
    plain = ia_eval.evaluate_person("mild", 0, settings, model)
    assert plain.deployed is None and "fed their own commands" not in ia_eval.format_report([plain])
    with pytest.raises(ValueError, match="unknown protocol"):
        ia_eval.evaluate_person("mild", 0, settings, model, "leaky")


def test_wrong_confident_is_split_into_wrong_way_and_changed() -> None:
    """Of Table II's wrong-confident, the diagnostics say how much was a wrong-way pulse
    and how much the filter actually replaced (the rest the standard map got wrong too)."""
    from assistio.usermodel.dataset import WINDOW, Windows
    from assistio.usermodel.evaluation import closed_loop, evaluate

    model = _hand_made()
    # A hard sip read as soft-sip (agreed with), one blown the wrong way (replaced), and a
    # soft puff lapsing to rest (the null is kept): all three wrong and confident.
    last = np.array([0.1, -0.1, 0.0], np.float32)
    measured = np.array([A["soft-sip"], A["soft-puff"], A["null"]], np.int8)
    target = np.array([A["hard-sip"], A["hard-sip"], A["soft-puff"]], np.int8)
    windows = Windows(
        pressure=np.repeat(last[:, None], WINDOW, axis=1), previous=target,
        previous_measured=measured, target=target, measured=measured, end=np.array([20, 21, 22]),
    )  # fmt: skip
    executed = closed_loop(model, windows)[0].executed
    assert [ACTIONS[a] for a in executed] == ["soft-sip", "soft-sip", "null"]
    result = evaluate(model, windows)
    # Means over the two prompted actions present (hard-sip: 2 windows, soft-puff: 1).
    assert result.wrong_confident == pytest.approx(100.0)
    assert result.wrong_confident_wrong_way == pytest.approx(25.0)  # half of hard-sip's
    assert result.wrong_confident_changed == pytest.approx(25.0)  # the replaced one
    assert "in 25.00 points the filter changed the measured action" in result.format()
