"""The `ia-map-adl` study: its pipeline variants, its table, CSVs and plots, one short run.

The variants are checked at `assistio check` level (validated, chain-checked, nothing
opened); the table functions on hand-made trials; the slow test runs every condition for
a couple of seconds, which ends each trial in a timeout and still gives the table.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from assistio import config, study
from assistio.errors import ConfigurationError
from assistio_sims.studies import ia_map_adl, results, trials
from assistio_sims.studies.ia_map_adl import (
    Condition,
    IaMapAdl,
    IaMapAdlConfig,
    Trial,
    build_variant,
    collection_session,
    format_table,
    model_path,
    save,
    summarise,
)

STUDIES = Path(__file__).resolve().parents[1] / "sims" / "studies"
FULL, QUICK = STUDIES / "ia-map-adl.toml", STUDIES / "ia-map-adl-quick.toml"

EXPECTED = {
    Condition.STD_MAP: ["threshold-map", "modal-control"],
    Condition.IA_MAP: ["threshold-map", "interface-aware-map", "modal-control"],
    Condition.STD_MAP_SAFETY: ["threshold-map", "modal-control", "potential-field-safety"],
    Condition.IA_MAP_SAFETY: ["threshold-map", "interface-aware-map", "modal-control",
                              "potential-field-safety"],
}  # fmt: skip


def _sim(cfg: config.PipelineConfig, plugin: str) -> object:
    [stage] = [s for s in cfg.sims if s.plugin == plugin]
    return stage.options


@pytest.mark.parametrize("condition", list(Condition))
def test_each_condition_inserts_its_filters_in_order(condition: Condition) -> None:
    base = config.load(FULL)
    model = Path("/models/moderate-3.safetensors")
    cfg = build_variant(base, condition, severity="moderate", seed=3, time_limit=12.0,
                        model=model)  # fmt: skip
    assert [f.plugin for f in cfg.filters] == EXPECTED[condition]
    assert cfg.study is None and cfg.path == base.path
    user, task = _sim(cfg, "sip-puff-adl-user"), _sim(cfg, "adl-task")
    assert (str(user.severity), user.seed, task.time_limit) == ("moderate", 3, 12.0)  # type: ignore[attr-defined]
    by_plugin = {f.plugin: f.options for f in cfg.filters}
    if condition.interface_aware:
        assert by_plugin["interface-aware-map"].model == str(model)  # type: ignore[attr-defined]
    if condition.safety:
        assert by_plugin["potential-field-safety"].scene == "adl-shelf"  # type: ignore[attr-defined]


def test_the_study_pipeline_itself_stays_std_map() -> None:
    base = config.load(FULL)
    build_variant(base, Condition.IA_MAP_SAFETY, severity="mild", seed=0, time_limit=None)
    assert [f.plugin for f in base.filters] == EXPECTED[Condition.STD_MAP]
    assert _sim(base, "adl-task").time_limit == 420.0  # type: ignore[attr-defined]


def test_a_study_pipeline_with_an_assisting_filter_is_refused(tmp_path: Path) -> None:
    text = QUICK.read_text().replace(
        '[[filters]]\nplugin = "modal-control"',
        '[[filters]]\nplugin = "potential-field-safety"\nscene = "adl-shelf"\n\n'
        '[[filters]]\nplugin = "modal-control"',
    )
    cfg = config.parse(text, tmp_path / "study.toml")
    with pytest.raises(ConfigurationError, match="Std-Map condition; remove 'potential-field"):
        build_variant(cfg, Condition.STD_MAP, severity="mild", seed=0, time_limit=None)


def test_the_safety_options_reach_the_filter(tmp_path: Path) -> None:
    base = config.load(FULL)
    options = base.study.options.safety  # type: ignore[union-attr]
    assert options == {"influence_distance": 0.05, "gain": 1e-6, "stop_distance": 0.01}
    cfg = build_variant(base, Condition.STD_MAP_SAFETY, severity="mild", seed=0,
                        time_limit=None, safety=options)  # fmt: skip
    field = {f.plugin: f.options for f in cfg.filters}["potential-field-safety"]
    assert (field.influence_distance, field.gain, field.stop_distance) == (0.05, 1e-6, 0.01)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "line, problem",
    [
        ("bogus = 1", r"\[study\] \(ia-map-adl\) safety: .*bogus: Extra inputs"),
        ("max_speed = -1.0", r"safety: .*max_speed: Input should be greater than 0"),
        ('scene = "table"', r"safety: .*leave out 'plugin' and 'scene'"),
    ],
)
def test_bad_safety_options_are_named_as_the_studys(
    tmp_path: Path, line: str, problem: str
) -> None:
    text = QUICK.read_text().replace("[study.safety]\n", f"[study.safety]\n{line}\n")
    with pytest.raises(ConfigurationError, match=problem):
        config.parse(text, tmp_path / "study.toml")


def test_the_shipped_studies_check_and_have_enough_users() -> None:
    full, quick = config.load(FULL), config.load(QUICK)
    plan = study.create(full)
    assert isinstance(plan, IaMapAdl) and len(plan.users()) >= 10
    assert set(plan.options.conditions) == set(Condition)
    lines = plan.check(full)
    assert any("IA-Map+Safety: threshold-map -> interface-aware-map" in line for line in lines)
    quick_plan = study.create(quick)
    assert isinstance(quick_plan, IaMapAdl) and len(quick_plan.users()) == 1
    assert len(quick_plan.options.conditions) == 4


def test_the_cached_model_depends_on_the_training_settings_and_the_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    short = IaMapAdlConfig(collection_sets=2, familiarisation_s=0.0)
    session = collection_session("mild", 0, short)
    a = model_path(tmp_path, "mild", 0, short, session)
    assert a == model_path(tmp_path, "mild", 0, short, collection_session("mild", 0, short))
    assert a != model_path(tmp_path, "mild", 0, short.model_copy(update={"epochs": 3}), session)
    assert a != model_path(tmp_path, "mild", 1, short, session)
    relabelled = dataclasses.replace(session, intended=np.roll(session.intended, 1))
    assert a != model_path(tmp_path, "mild", 0, short, relabelled)
    other = collection_session("mild", 1, short)
    assert a.name[-20:] != model_path(tmp_path, "mild", 0, short, other).name[-20:]
    # A new default of the model's training (not a study override) trains a new model too.
    defaults = ia_map_adl.TrainingConfig
    monkeypatch.setattr(ia_map_adl, "TrainingConfig", lambda: dataclasses.replace(
        defaults(), batch_size=defaults().batch_size * 2))  # fmt: skip
    assert a != model_path(tmp_path, "mild", 0, short, session)
    monkeypatch.undo()
    # So does a new revision of the training code.
    monkeypatch.setattr(ia_map_adl, "TRAINING_REVISION", ia_map_adl.TRAINING_REVISION + 1)
    assert a != model_path(tmp_path, "mild", 0, short, session)


def _trial(condition: Condition, seed: int, outcome: str, time_s: float, collisions: int,
           switches: int, unintended: int) -> Trial:  # fmt: skip
    return Trial(condition, "mild", seed, outcome, time_s, collisions, switches, unintended)


TRIALS = [
    _trial(Condition.STD_MAP, 0, "success", 100.0, 4, 30, 6),
    _trial(Condition.STD_MAP, 1, "timeout", 420.0, 6, 50, 10),
    _trial(Condition.IA_MAP, 0, "success", 90.0, 2, 24, 1),
    _trial(Condition.IA_MAP, 1, "success", 110.0, 2, 26, 3),
    _trial(Condition.STD_MAP_SAFETY, 0, "dropped", 200.0, 1, 40, 5),
]


def test_the_summary_is_per_condition_with_time_over_successes() -> None:
    rows = {s.condition: s for s in summarise(TRIALS)}
    assert list(rows) == [Condition.STD_MAP, Condition.IA_MAP, Condition.STD_MAP_SAFETY]
    std, ia, safety = (rows[c] for c in (Condition.STD_MAP, Condition.IA_MAP,
                                         Condition.STD_MAP_SAFETY))
    assert (std.trials, std.success_rate, std.time) == (2, 0.5, (100.0, 0.0))
    assert ia.time == pytest.approx((100.0, math.sqrt(200.0)))
    assert std.collisions == pytest.approx((5.0, math.sqrt(2.0)))
    assert ia.unintended_switches == pytest.approx((2.0, math.sqrt(2.0)))
    assert safety.success_rate == 0.0 and math.isnan(safety.time[0])


def test_the_table_prints_every_condition_and_metric() -> None:
    table = format_table(TRIALS)
    header, rule, *rows, note = table.splitlines()
    assert all(c in header for c in ("success", "time (s)", "collisions", "mode switches",
                                     "unintended"))  # fmt: skip
    assert set(rule) == {"-"}
    assert rows[0].startswith("Std-Map ") and "50 %" in rows[0] and "5.0 ± 1.4" in rows[0]
    assert rows[1].startswith("IA-Map ") and "100.0 ± 14.1" in rows[1]
    assert re.search(r"Std-Map\+Safety\s+1\s+0 %\s+-\s", rows[2])
    assert "2 simulated users" in note


def test_save_writes_the_table_both_csvs_and_the_plots(tmp_path: Path) -> None:
    paths = save(TRIALS, tmp_path / "out")
    names = {p.name for p in paths}
    assert names == {"table.txt", "trials.csv", "summary.csv", "fig8-collisions.png",
                     "fig9-time-success.png", "mode-switches.png"}  # fmt: skip
    assert (tmp_path / "out" / "table.txt").read_text() == format_table(TRIALS) + "\n"
    with (tmp_path / "out" / "trials.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(TRIALS) and rows[2]["condition"] == "ia-map"
    assert rows[1]["outcome"] == "timeout" and rows[1]["unintended_switches"] == "10"
    with (tmp_path / "out" / "summary.csv").open() as fh:
        summary = list(csv.DictReader(fh))
    assert [r["condition"] for r in summary] == ["std-map", "ia-map", "std-map+safety"]
    assert float(summary[0]["success_rate"]) == 0.5
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_every_condition_runs_a_short_trial_to_a_timeout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "results"
    text = re.sub(r'out_dir = "[^"]*"', f'out_dir = "{out}"', QUICK.read_text())
    text = re.sub(r"^time_limit = [0-9.]+", "time_limit = 2.0", text, count=1, flags=re.M)
    cfg = config.parse(text, tmp_path / "ia-map-adl-quick.toml")
    plan = study.create(cfg)
    assert plan is not None
    assert plan.run(cfg, study.RunOptions(quiet=True)) == 0
    printed = capsys.readouterr().out
    table = (out / "table.txt").read_text()
    assert table in printed
    for condition in Condition:
        assert f"{condition.label} mild-0: timeout" in printed
    with (out / "trials.csv").open() as fh:
        assert {r["outcome"] for r in csv.DictReader(fh)} == {"timeout"}
    assert len(list((out / "models").glob("*.safetensors"))) == 1


def _quick(tmp_path: Path, **replace: str) -> config.PipelineConfig:
    text = re.sub(r'out_dir = "[^"]*"', f'out_dir = "{tmp_path / "results"}"', QUICK.read_text())
    for old, new in replace.items():
        text = re.sub(old, new, text, count=1, flags=re.M)
    return config.parse(text, tmp_path / "ia-map-adl-quick.toml")


def test_missing_torch_is_one_line_before_any_training_or_trial(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = _quick(tmp_path, **{r"^collection_sets = \d+": "collection_sets = 2"})
    plan = study.create(cfg)
    assert isinstance(plan, IaMapAdl)
    find_spec = trials.importlib.util.find_spec
    monkeypatch.setattr(trials.importlib.util, "find_spec",
                        lambda name: None if name == "torch" else find_spec(name))  # fmt: skip
    with pytest.raises(trials.MissingDependency) as err:
        plan.prepare(cfg, study.RunOptions(quiet=True))
    assert str(err.value) == (
        "ia-map-adl: training the IA-Map users' models needs torch: "
        "pip install torch==2.13.0 (the CPU build; see the README)"
    )
    assert not (tmp_path / "results").exists()


def test_without_matplotlib_the_study_says_so_first_and_saves_all_but_the_plots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(results, "plots_missing", lambda: "no plots: matplotlib is missing")
    cfg = _quick(tmp_path, **{r"^seeds = \[0\]": 'seeds = [0, 1]\nconditions = ["std-map"]'})
    plan = study.create(cfg)
    assert isinstance(plan, IaMapAdl)
    jobs = plan.prepare(cfg, study.RunOptions(duration=5.0, record=tmp_path / "logs"))
    assert [(j.condition, j.seed, j.time_limit, j.model) for j in jobs] == [
        (Condition.STD_MAP, 0, 5.0, None), (Condition.STD_MAP, 1, 5.0, None)]  # fmt: skip
    assert jobs[1].record == str(tmp_path / "logs" / "std-map-mild-1.mcap")
    assert capsys.readouterr().err == "ia-map-adl: no plots: matplotlib is missing\n"
    names = {p.name for p in save(TRIALS, tmp_path / "out")}
    assert names == {"table.txt", "trials.csv", "summary.csv"}
