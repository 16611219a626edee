"""A study's results: mean ± sd, the printed table, CSV files and plots.

Plots need matplotlib (a dependency of assistio-sims); where it is missing a study says
so in one line before any work (`plots_missing`) and saves everything but the plots.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import statistics
from collections.abc import Callable, Hashable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)


def mean_sd(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value, NaN for none)."""
    if not values:
        return float("nan"), float("nan")
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return statistics.fmean(values), sd


def pm(value: tuple[float, float], digits: int = 1) -> str:
    """'12.3 ± 4.5', or '-' for no value."""
    mean, sd = value
    return "-" if mean != mean else f"{mean:.{digits}f} ± {sd:.{digits}f}"


def groups(records: Iterable[T], key: Callable[[T], K]) -> dict[K, list[T]]:
    """The records by `key`, in the order the keys first appear."""
    out: dict[K, list[T]] = {}
    for record in records:
        out.setdefault(key(record), []).append(record)
    return out


def table(columns: Sequence[str], rows: Sequence[Sequence[str]], note: str = "") -> str:
    """Left-aligned columns under a rule, with an optional note below."""
    widths = [max(len(r[i]) for r in [columns, *rows]) for i in range(len(columns))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
             for row in [columns, *rows]]  # fmt: skip
    lines.insert(1, "-" * len(lines[0]))
    if note:
        lines.append(note)
    return "\n".join(lines)


def write_records(records: Sequence[Any], fields: Sequence[str], path: Path) -> Path:
    """One CSV row per dataclass record, for any later analysis."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        for record in records:
            writer.writerow(dataclasses.asdict(record))
    return path


def write_rows(header: Sequence[str], rows: Iterable[Sequence[Any]], path: Path) -> Path:
    """A CSV file of `rows` under `header`."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def plots_missing() -> str | None:
    """Why no plots can be made, or None when they can."""
    if importlib.util.find_spec("matplotlib") is None:
        return "no plots: matplotlib is not installed (pip install matplotlib)"
    return None


def pyplot() -> Any:
    """`matplotlib.pyplot`, drawing to files only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)
    return path
