"""The Study contract: a `[study]` table turns a pipeline into a comparison of variants.

`assistio run` hands a pipeline with `[study]` to its study plugin, which runs each
condition as an ordinary `Runner` run of a variant of the pipeline (built with
`config.variant`) and reports the study's metrics; the core knows nothing of the
conditions, so a study can live in any distribution (entry-point group
`assistio.studies`).
"""

from __future__ import annotations

import argparse
from abc import abstractmethod
from collections.abc import Sequence

from assistio.config import PipelineConfig
from assistio.errors import ConfigurationError
from assistio.plugin import Plugin, PluginConfig


class Study(Plugin):
    """Runs the conditions of one study; options come from `[study]`, validated by `Config`."""

    def __init__(self, config: PluginConfig, *, name: str) -> None:
        self.config = config
        self.name = name

    def check(self, pipeline: PipelineConfig) -> Sequence[str]:
        """Validate what `run` would build (e.g. every variant), without opening a device.

        Returns lines for `assistio check` to print; raise `ConfigurationError` on a problem.
        """
        return ()

    @abstractmethod
    def run(self, pipeline: PipelineConfig, *, args: argparse.Namespace) -> int:
        """Run every condition and report; the exit code of `assistio run`."""


def create(pipeline: PipelineConfig) -> Study | None:
    """The study plugin named by `[study]`, or None for a plain pipeline."""
    stage = pipeline.study
    if stage is None:
        return None
    if not (isinstance(stage.cls, type) and issubclass(stage.cls, Study)):
        raise ConfigurationError(
            f"{pipeline.path}: [study] plugin: {stage.plugin!r} is not a study "
            "(an assistio.study.Study)"
        )
    return stage.cls(stage.options, name=stage.name)
