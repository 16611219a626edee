"""`[study]`: validated like any stage, checked by `assistio check`, run by its plugin.

The core only validates the table and hands the pipeline over; what a study does with
it belongs to the study (see tests/test_ia_map_adl.py for a real one).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from assistio import cli, config, registry, study
from assistio.errors import ConfigurationError
from fixtures.studies import CountingStudy
from pipelines import pipeline

STUDY = '\n[study]\nplugin = "fixtures.studies:CountingStudy"\ntrials = 3\nlabel = "std"\n'


def test_the_study_group_is_registered() -> None:
    assert registry.GROUPS["study"] == "assistio.studies"
    names = [e.name for e in registry.entries("study")]
    assert "ia-map-adl" in names  # from assistio-sims


def test_a_plain_pipeline_has_no_study(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path)
    assert cfg.study is None and study.create(cfg) is None


def test_the_study_table_is_validated_by_the_plugins_config(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path, extra=STUDY)
    assert cfg.study is not None and cfg.study.kind == "study"
    assert cfg.study.options.trials == 3  # type: ignore[attr-defined]
    assert isinstance(study.create(cfg), CountingStudy)


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        ('[study]\nplugin = "fixtures.studies:CountingStudy"\nrepeats = 2\n',
         "[study] (fixtures.studies:CountingStudy) repeats: unknown key"),
        ('[study]\nplugin = "fixtures.studies:CountingStudy"\ntrials = "many"\n',
         "[study] (fixtures.studies:CountingStudy) trials:"),
        ("[study]\ntrials = 2\n", "[study] plugin: a plugin name (string) is required"),
        ('[study]\nplugin = "no-such-study"\n', "no installed study plugin is named"),
    ],
)
def test_study_errors_name_the_table_and_key(tmp_path: Path, table: str, expected: str) -> None:
    with pytest.raises(ConfigurationError) as err:
        pipeline(tmp_path, extra="\n" + table)
    assert expected in str(err.value)


def test_a_study_that_is_not_a_table_is_an_error(tmp_path: Path) -> None:
    text = 'study = "ia-map-adl"\n' + pipeline(tmp_path).path.read_text()
    with pytest.raises(ConfigurationError, match=r"\[study\] must be a table"):
        config.parse(text, tmp_path / "p.toml")


def test_a_class_that_is_no_study_is_refused(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path, extra='\n[study]\nplugin = "fixtures.studies:NotAStudy"\n')
    with pytest.raises(ConfigurationError, match="is not a study"):
        study.create(cfg)


def test_a_variant_is_a_plain_pipeline_named_after_the_study_file(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path, extra=STUDY)
    raw = dict(cfg.raw)
    raw["filters"] = [*raw["filters"], {"plugin": "passthrough"}]
    variant = config.variant(cfg, raw)
    assert variant.study is None and variant.path == cfg.path
    assert [f.plugin for f in variant.filters] == ["axes-to-twist", "passthrough"]
    assert [f.plugin for f in cfg.filters] == ["axes-to-twist"]  # the study's own is untouched
    raw["filters"].append({"plugin": "passthrough", "nmae": "typo"})
    with pytest.raises(ConfigurationError, match=r"filters\[2\].*nmae: unknown key"):
        config.variant(cfg, raw)


def test_check_prints_the_studys_own_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = pipeline(tmp_path, extra=STUDY)
    assert cli.main(["check", str(cfg.path)]) == 0
    out = capsys.readouterr().out
    assert "study countingstudy" in out and "3 trials of std" in out


def test_run_hands_the_pipeline_to_the_study(tmp_path: Path) -> None:
    cfg = pipeline(tmp_path, extra=STUDY)
    CountingStudy.calls.clear()
    record = tmp_path / "logs"
    assert cli.main(["run", "--quiet", "--duration", "2", "--record", str(record),
                     str(cfg.path)]) == 7  # fmt: skip
    [(handed, options)] = CountingStudy.calls
    assert handed.path == cfg.path and handed.study is not None
    assert options == study.RunOptions(duration=2.0, record=record, quiet=True)
