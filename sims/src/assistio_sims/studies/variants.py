"""A study's pipeline variants: its own pipeline (the control condition) with filters added.

A condition is the study pipeline with some filters inserted at named places in the
chain; each variant is validated and chain-checked like `assistio check` does, so a
bad condition fails before anything runs.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from assistio import config, registry
from assistio.config import PipelineConfig
from assistio.errors import ConfigurationError
from assistio.pipeline import check_chain


@dataclass(frozen=True, slots=True)
class Insert:
    """A `[[filters]]` table put right after the chain's filter whose plugin is `after`."""

    after: str
    table: Mapping[str, Any]


def tables(
    pipeline: PipelineConfig,
    inserts: Sequence[Insert],
    *,
    absent: Iterable[str] = (),
    control: str = "control",
) -> dict[str, Any]:
    """A copy of the study's tables without `[study]`, with each insert in place, in order.

    The plugins named in `absent` (those the conditions add) must not be in the study's
    own chain: it is the `control` condition.
    """
    raw = copy.deepcopy(dict(pipeline.raw))
    raw.pop("study", None)
    filters: list[Any] = raw.setdefault("filters", [])
    present = {_plugin(f) for f in filters}
    for name in absent:
        if name in present:
            raise ConfigurationError(f"{pipeline.path}: [[filters]]: the study pipeline is the "
                                     f"{control} condition; remove {name!r}")  # fmt: skip
    for insert in inserts:
        names = [_plugin(f) for f in filters]
        if insert.after not in names:
            raise ConfigurationError(f"{pipeline.path}: [[filters]]: needs a {insert.after!r} "
                                     f"filter to put {insert.table['plugin']!r} after")  # fmt: skip
        filters.insert(names.index(insert.after) + 1, dict(insert.table))
    return raw


def build(pipeline: PipelineConfig, raw: Mapping[str, Any]) -> PipelineConfig:
    """The variant of `pipeline` made of `raw`, validated and chain-checked."""
    cfg = config.variant(pipeline, raw)
    check_chain(cfg)
    return cfg


def _plugin(table: Mapping[str, Any]) -> str:
    return registry.normalise(str(table.get("plugin", "")))
