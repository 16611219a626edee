"""A filter that changes nothing: a placeholder stage and the unit of overhead benchmarks."""

from __future__ import annotations

from assistio.filter import Filter
from assistio.frame import Frame


class Passthrough(Filter):
    """Reads and writes nothing; the pipeline still times, checks and records it."""

    def step(self, frame: Frame) -> None:
        return None
