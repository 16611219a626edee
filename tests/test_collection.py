"""The data collection task: schedule, state machine, screen, real-time session, CLI.

The state machine is driven here by hand-made pressure and an ideal person who does
exactly what the screen says; the simulated users of the studies drive the same class.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from assistio import cli
from assistio.collection import (
    ACTIONS,
    CollectionTask,
    Phase,
    Recorder,
    Stage,
    TaskSettings,
    TaskView,
    schedule,
)
from assistio.collection.schedule import HARD
from assistio.collection.screen import render
from assistio.collection.session import RealTime, run
from assistio.errors import DeviceFault
from assistio.interface import Interface, InterfaceInfo
from assistio.messages import InterfaceSample, SipPuff
from assistio.plugin import PluginConfig

S = SipPuff
RATE = 120.0
DT = 1.0 / RATE
LEVEL = {S.HARD_SIP: 0.8, S.SOFT_SIP: 0.15, S.NULL: 0.0, S.SOFT_PUFF: -0.15, S.HARD_PUFF: -0.8}
QUICK = TaskSettings(familiarisation_s=0.0, set_countdown_s=0.5, gap_s=0.25, break_s=2.0,
                     soft_hold_s=1.0, null_hold_s=0.5, prompt_timeout_s=3.0)  # fmt: skip


def ideal(view: TaskView) -> float:
    """A person who breathes exactly the prompted action, at once."""
    if view.stage is Stage.PROMPT and view.prompts is not None and view.active is not None:
        return LEVEL[view.prompts[view.active]]
    return 0.0


def drive(task: CollectionTask, seconds: float | None = None) -> list[tuple[float, object]]:
    """Run the ideal person until done (or `seconds`); returns (t, tick) per sample."""
    ticks = []
    k = 0
    while not task.done and (seconds is None or k * DT < seconds):
        ticks.append((k * DT, task.step(k * DT, ideal(task.view))))
        k += 1
    return ticks


def started(settings: TaskSettings = QUICK, seed: int = 0) -> tuple[CollectionTask, float]:
    """A task at the start of its first prompt; returns it and the time."""
    task = CollectionTask(settings, seed=seed)
    t = 0.0
    while task.view.stage is not Stage.PROMPT:
        task.step(t, 0.0)
        t += DT
    return task, t


# Schedule ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_the_schedule_is_32_distinct_balanced_sets_of_three(seed: int) -> None:
    sets = schedule(seed)
    assert len(sets) == 32 and all(len(s) == 3 for s in sets) and len(set(sets)) == 32
    counts = Counter(a for s in sets for a in s)
    assert set(counts) == set(ACTIONS)
    assert max(counts.values()) - min(counts.values()) <= 1  # 96 prompts: 19 or 20 each
    assert schedule(seed) == sets and schedule(seed + 1) != sets


def test_breaks_come_every_8_sets_but_not_after_the_last() -> None:
    task = CollectionTask(QUICK, seed=3)
    ticks = drive(task)
    phases = np.array([tick.phase for _, tick in ticks])
    starts = np.flatnonzero(np.diff((phases == Phase.REST).astype(int)) == 1) + 1
    assert len(starts) == 3
    # Prompts completed before each break: 8, 16, 24 sets of three.
    prompts = np.array([tick.prompt for _, tick in ticks])
    assert [prompts[:s].max() + 1 for s in starts] == [24, 48, 72]
    assert len(task.results) == 96 and all(r.completed for r in task.results)
    assert [r.action for r in task.results] == [a for s in task.sets for a in s]
    rest = np.flatnonzero(phases == Phase.REST)
    assert len(rest) == pytest.approx(3 * QUICK.break_s * RATE, abs=3)


# State machine ----------------------------------------------------------------------------


def first_prompt_of(kind: frozenset[SipPuff] | set[SipPuff], settings: TaskSettings = QUICK
                    ) -> tuple[CollectionTask, float, SipPuff]:  # fmt: skip
    """A task whose first prompt is of `kind`, at its start."""
    for seed in range(50):
        task, t = started(settings, seed)
        action = task.sets[0][0]
        if action in kind:
            return task, t, action
    raise AssertionError("no schedule starts with such a prompt")


def test_a_soft_prompt_completes_after_the_hold_time_with_the_dot_moving() -> None:
    task, t, action = first_prompt_of({S.SOFT_SIP, S.SOFT_PUFF})
    dots = []
    held = 0.0
    k = 0
    while task.view.stage is Stage.PROMPT:
        # In the band for 0.5 s, out of it (dead band) for 0.3 s, then in again.
        out = 0.5 <= k * DT < 0.8
        pressure = np.sign(LEVEL[action]) * 0.4 if out else LEVEL[action]
        tick = task.step(t, pressure)
        assert tick.shown == action and tick.phase is Phase.COLLECTION and tick.prompt == 0
        held += 0.0 if out else DT
        dots.append(task.view.dot)
        t += DT
        k += 1
    assert np.all(np.diff(dots) >= 0) and dots[-1] == 1.0  # the dot reached the next prompt
    assert 0.45 < dots[round(0.55 * RATE)] == dots[round(0.75 * RATE)] < 0.55  # held still
    assert held == pytest.approx(QUICK.soft_hold_s, abs=2 * DT)
    assert task.results[0].completed and task.view.stage is Stage.GAP
    assert task.results[0].end - task.results[0].start == pytest.approx(1.3, abs=3 * DT)


def test_a_hard_prompt_completes_once_the_threshold_map_sees_it() -> None:
    task, t, action = first_prompt_of(HARD)
    sign = 1.0 if action == S.HARD_SIP else -1.0
    # Passing through the soft band, the dead band, and a wrong-way pulse do not count.
    for pressure in (0.1 * sign, 0.2 * sign, 0.4 * sign, -0.8 * sign, 0.0):
        task.step(t, pressure)
        t += DT
        assert task.view.stage is Stage.PROMPT and task.view.dot == 0.0
    task.step(t, 0.55 * sign)  # over hard_min (0.5)
    assert task.view.stage is Stage.GAP and task.view.dot == 1.0
    assert task.results[-1].completed and task.results[-1].action == action


def test_a_prompt_not_done_in_time_is_missed_and_the_task_moves_on() -> None:
    task, t, action = first_prompt_of({S.SOFT_SIP, S.SOFT_PUFF, *HARD})
    for _ in range(round(QUICK.prompt_timeout_s * RATE) + 1):
        task.step(t, -LEVEL[action])  # the opposite action throughout
        t += DT
    assert task.results == [task.results[0]] and not task.results[0].completed
    assert task.view.completed[0] is False and task.view.stage is Stage.GAP


def test_familiarisation_shows_feedback_then_collection_does_not() -> None:
    settings = TaskSettings(familiarisation_s=8.0, set_countdown_s=0.5, gap_s=0.25,
                            soft_hold_s=1.0, null_hold_s=0.5, sets=2)  # fmt: skip
    task = CollectionTask(settings, seed=1)
    views = []
    k = 0
    while not task.done:
        task.step(k * DT, ideal(task.view) + 0.01)
        views.append(task.view)
        k += 1
    practice = [v for v in views if v.phase is Phase.FAMILIARISATION]
    collection = [v for v in views if v.phase is Phase.COLLECTION]
    assert practice and collection
    assert all(v.feedback is not None for v in practice)
    assert all(v.feedback is None for v in collection)
    assert practice[-1].t >= 8.0 and practice[-1].t < collection[0].t
    assert any(v.stage is Stage.HANDOVER and v.phase is Phase.REST for v in views)
    assert [r.phase for r in task.results].count(Phase.COLLECTION) == 6
    lines = render(practice[len(practice) // 2], task.thresholds)
    assert any(line.startswith("puff ") and line.endswith(" sip") for line in lines)
    assert not any("puff " in line for line in render(collection[10], task.thresholds))


def test_the_screen_shows_the_set_countdown_and_the_dot() -> None:
    task, t, action = first_prompt_of({S.SOFT_SIP, S.SOFT_PUFF})
    for _ in range(round(0.5 * RATE)):
        task.step(t, LEVEL[action])
        t += DT
    view = task.view
    lines = render(view, task.thresholds, width=80)
    assert "set 1 of 32" in lines[0]
    row = lines[2]
    assert row.count("●") == 1 and action.value.replace("-", " ").upper() in row
    # The dot is half-way along the first channel.
    first, second = row.index("]"), row.index("[", 1)
    assert 0.35 < (row.index("●") - first) / (second - first) < 0.65
    assert f"{view.remaining_s:4.1f} s" in lines[3]
    assert "\x1b[" in render(view, task.thresholds, color=True)[2]


# Recorder and real-time session ---------------------------------------------------------------


class FakeClock(RealTime):
    """Time that advances only when the session sleeps."""

    def __init__(self) -> None:
        super().__init__(now=self._now, sleep=self._sleep)
        self.t = 100.0

    def _now(self) -> float:
        return self.t

    def _sleep(self, seconds: float) -> None:
        self.t += seconds


class ClockedInterface(Interface):
    """Pressure as a function of the fake clock; silent (same seq) after `dies_at`."""

    def __init__(self, clock: FakeClock, level: float, dies_at: float = float("inf")) -> None:
        super().__init__(PluginConfig(), name="fake")
        self.clock, self.level, self.dies_at = clock, level, dies_at
        self.seq = 0

    @property
    def info(self) -> InterfaceInfo:
        return InterfaceInfo(("pressure",), ("1",), RATE)

    def _read(self) -> InterfaceSample:
        if self.clock.t - 100.0 < self.dies_at:
            self.seq += 1
        return InterfaceSample(self.clock.t, self.seq, np.array([self.level]))


def test_a_session_records_at_the_task_rate_with_prompt_labels() -> None:
    clock = FakeClock()
    settings = TaskSettings(sets=1, familiarisation_s=0, set_countdown_s=0.5, gap_s=0.25,
                            soft_hold_s=1.0, null_hold_s=0.5, prompt_timeout_s=1.0)  # fmt: skip
    task = CollectionTask(settings, seed=0)
    recorder = Recorder(capacity=16)  # grows as needed
    with ClockedInterface(clock, level=0.0) as interface:
        interface.activate()
        run(interface, task, recorder, channel=0, clock=clock)
    data = recorder.arrays()
    assert np.allclose(np.diff(data["t"]), DT)
    shown = [r.action for r in task.results]
    for index, action in enumerate(shown):
        labels = set(data["intended"][data["prompt"] == index])
        assert labels == {ACTIONS.index(action)}  # a real user's label is the prompt shown
    assert set(data["intended"][data["prompt"] == -1]) == {ACTIONS.index(S.NULL)}
    null_done = [r.completed for r in task.results if r.action == S.NULL]
    assert all(null_done) and not any(r.completed for r in task.results if r.action != S.NULL)


def test_a_session_stops_when_the_device_goes_silent() -> None:
    clock = FakeClock()
    task = CollectionTask(QUICK, seed=0)
    with (
        ClockedInterface(clock, level=0.0, dies_at=2.0) as interface,
        pytest.raises(DeviceFault, match="no samples"),
    ):
        run(interface, task, Recorder(), channel=0, clock=clock)
    assert 2.9 < clock.t - 100.0 < 3.2


# The simulated user -------------------------------------------------------------------------


def test_a_simulated_collection_writes_a_valid_7_minute_file(tmp_path: Path) -> None:
    from assistio.usermodel.dataset import load_collection
    from assistio_sims.operators.collection_user import save_session

    path = save_session(tmp_path / "mild.npz", "mild", seed=4)
    data = np.load(path, allow_pickle=False)
    loaded = load_collection(path)
    assert loaded is not None
    t, phase, prompt = data["t"], data["phase"], data["prompt"]
    assert np.allclose(np.diff(t), DT)
    assert data["pressure"].dtype == np.float32 and data["intended"].dtype == np.int8
    collection = (phase != Phase.FAMILIARISATION).sum() * DT
    # The paper's 431 s on average; a mild user is a little quicker (~400 s), after 1 min of
    # familiarisation.
    assert 370 < collection < 480
    assert set(np.unique(phase)) == {0, 1, 2}
    assert len(np.unique(prompt[(phase == 1) & (prompt >= 0)])) == 96
    labels = np.bincount(data["intended"][phase == 1], minlength=5)
    assert np.all(labels > 500)  # every action is represented, hard ones too
    # The prompts shown are in the metadata; the ground truth is what the person does,
    # which follows them after a reaction, so it mostly but not always agrees.
    prompts = {p["index"]: ACTIONS.index(S(p["action"])) for p in loaded.meta["prompts"]}
    assert len(prompts) == len(np.unique(prompt[prompt >= 0]))
    shown = np.array([prompts.get(int(k), ACTIONS.index(S.NULL)) for k in prompt])
    agree = (shown == data["intended"])[phase == 1].mean()
    assert 0.7 < agree < 0.97


def test_the_recorder_keeps_every_prompt_with_its_timing() -> None:
    task = CollectionTask(QUICK, seed=1)
    recorder = Recorder()
    k = 0
    while not task.done:
        recorder.add(k * DT + 5.0, 0.0, task.step(k * DT + 5.0, ideal(task.view)), S.NULL)
        k += 1
    prompts = recorder.collection({"source": "test"}).meta["prompts"]
    assert [(p["index"], p["action"]) for p in prompts] == [
        (r.index, str(r.action)) for r in task.results
    ]
    for p, r in zip(prompts, task.results, strict=True):  # file time starts at the first sample
        assert p["start"] == pytest.approx(r.start - 5.0, abs=DT)
        assert p["start"] <= p["end"] <= r.end - 5.0 + 1e-6
    data = recorder.arrays()
    first = prompts[3]
    inside = np.flatnonzero(data["prompt"] == first["index"])
    assert data["t"][inside[[0, -1]]] == pytest.approx([first["start"], first["end"]])
    assert set(data["intended"]) == {ACTIONS.index(S.NULL)}  # the label given, not the prompt


def test_a_simulated_label_starts_when_the_person_reacts() -> None:
    """The prompt comes first; the label changes when the pressure starts to follow it."""
    from assistio_sims.operators.collection_user import collect, person

    settings = TaskSettings(sets=8, familiarisation_s=0.0, break_s=1.0, gap_s=0.75)  # from rest
    recorder, _ = collect("moderate", seed=2, settings=settings)
    data, prompts = recorder.arrays(), recorder.prompts()
    labels, pressure = data["intended"], data["pressure"]
    profile = person("moderate", 2)
    delays = []
    for p in prompts:
        action = ACTIONS.index(SipPuff(p["action"]))
        if p["action"] == "null":
            continue
        shown = np.flatnonzero(data["prompt"] == p["index"])
        assert labels[shown[0]] != action  # at the prompt the person is still at rest
        onset = shown[0] + np.argmax(labels[shown[0] :] == action)
        assert np.all(labels[shown[0] : onset] == ACTIONS.index(S.NULL))
        assert np.abs(pressure[onset + 2]) > np.abs(pressure[onset - 1])  # it starts moving
        delays.append((onset - shown[0]) * DT)
    assert len(delays) > 12
    assert profile.reaction_s <= min(delays) and max(delays) < profile.reaction_s + 0.6


def test_a_simulated_person_runs_straight_on_into_the_next_prompt() -> None:
    """Without a rest between prompts, the previous action lasts until the person reacts."""
    from assistio_sims.operators.collection_user import collect, person

    settings = TaskSettings(sets=8, familiarisation_s=0.0, break_s=1.0)
    recorder, _ = collect("moderate", seed=2, settings=settings)
    data, prompts = recorder.arrays(), recorder.prompts()
    labels = data["intended"]
    reaction = person("moderate", 2).reaction_s
    straight_on = 0
    for p in prompts:
        shown = np.flatnonzero(data["prompt"] == p["index"])
        before = labels[shown[0] - 1]
        action = ACTIONS.index(SipPuff(p["action"]))
        if before in (action, ACTIONS.index(S.NULL)):
            continue
        straight_on += 1
        assert labels[shown[0]] == before  # still doing the previous action
        onset = shown[0] + np.argmax(labels[shown[0] :] != before)
        assert (onset - shown[0]) * DT >= reaction - DT  # the reaction, to a sample
    assert straight_on > 5


# CLI --------------------------------------------------------------------------------------------


def test_collect_without_the_device_is_one_line_and_exit_1(tmp_path: Path) -> None:
    out = tmp_path / "c.npz"
    result = subprocess.run(
        [sys.executable, "-m", "assistio.cli", "collect", "--interface", "breeze",
         "--set", "transport=inprocess", "--out", str(out)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and "no Breeze found" in result.stderr
    assert not out.exists()


@pytest.mark.parametrize("keep", [False, True])
def test_collect_with_the_emulated_breeze_interrupted(
    tmp_path: Path, keep: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    from assistio.sim import SimContext
    from assistio_sims.breeze import BreezeEmulator, BreezeEmulatorConfig

    path = f"inprocess:collect-{keep}"
    emulator = BreezeEmulator(
        BreezeEmulatorConfig(path=path, pressure_pa=600.0), SimContext(), "breeze"
    )
    emulator.start()
    out = tmp_path / "c.npz"
    timer = threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT))
    # A shell's background job inherits SIGINT ignored; Ctrl-C must still reach the task.
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        timer.start()
        argv = ["collect", "--set", "transport=inprocess", "--set", f"path={path}",
                "--out", str(out), "--familiarisation", "5"]  # fmt: skip
        code = cli.main([*argv, "--keep-partial"] if keep else argv)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, handler)
        emulator.stop()
    assert code == 130
    assert out.exists() == keep
    if keep:
        data = np.load(out, allow_pickle=False)
        assert 1.0 < data["t"][-1] < 2.0
        assert np.all(data["phase"] == 0)
        # 600 Pa is a soft sip: quantised to the Breeze's counts, normalised.
        assert np.median(data["pressure"]) == pytest.approx(600 / 4000, abs=0.01)
    else:
        assert "nothing saved" in capsys.readouterr().err
