"""`assistio run` of a study stopped by SIGTERM, by Ctrl-C, and by Ctrl-C twice.

Each test runs a tiny two-job study (Std-Map only, four users, 3 s trials on the
simulated clock) as a process of its own session, waits until a trial has finished,
signals, and then checks what a person would see: the one-line "stopped" message, the
README's exit code, the table of the trials that finished, and no process of the
study's tree left 5 s after it exited. Ctrl-C is a SIGINT to the whole process group,
as a terminal sends it.
"""

from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import pytest
from process_tree import needs_proc, stop_when

QUICK = Path(__file__).resolve().parents[1] / "sims" / "studies" / "ia-map-adl-quick.toml"
#: `assistio` as its console script runs it, without depending on PATH.
ASSISTIO = [sys.executable, "-m", "assistio.cli"]
TRIAL_LINE = re.compile(r"^    Std-Map mild-\d: timeout, ")

pytestmark = [pytest.mark.slow, needs_proc]


def _tiny_study(tmp_path: Path) -> Path:
    text = QUICK.read_text()
    text = re.sub(r'out_dir = "[^"]*"', f'out_dir = "{tmp_path / "results"}"', text)
    text = re.sub(r"^time_limit = [0-9.]+", "time_limit = 3.0", text, count=1, flags=re.M)
    text = text.replace("seeds = [0]", 'seeds = [0, 1, 2, 3]\nconditions = ["std-map"]')
    assert 'conditions = ["std-map"]' in text and "jobs = 2" in text
    path = tmp_path / "tiny-study.toml"
    path.write_text(text)
    return path


def _stop_study(tmp_path: Path, send: list[tuple[str, int]]) -> tuple[int, list[str], str]:
    """Run the tiny study, wait for a finished trial, send the signals; see `stop_when`."""
    return stop_when([*ASSISTIO, "run", "--quiet", str(_tiny_study(tmp_path))], TRIAL_LINE, send)


def _check_stopped(code: int, out: list[str], err: str, name: str, expected: int) -> None:
    assert code == expected, err
    assert "Traceback" not in err and "Fatal" not in err, err
    [message] = err.strip().splitlines()
    match = re.fullmatch(rf"assistio: stopped: interrupted by {name} "
                         r"\((\d) of 4 trials finished\)", message)  # fmt: skip
    assert match is not None, message
    finished = int(match.group(1))
    assert 1 <= finished < 4
    assert sum(bool(TRIAL_LINE.match(line)) for line in out) == finished
    header = out.index(next(line for line in out if line.startswith("condition  trials")))
    row = out[header + 2]
    assert re.match(rf"Std-Map\s+{finished}\s+0 %\s+-\s", row), row
    users = f"{finished} simulated user{'s' if finished != 1 else ''}"
    assert out[header + 3].startswith(f"({users};")
    assert not any(line.startswith("saved: ") for line in out)  # a partial run saves nothing


@pytest.mark.parametrize(
    ("send", "name", "expected"),
    [
        ([("parent", signal.SIGTERM)], "SIGTERM", 143),
        ([("group", signal.SIGINT)], "SIGINT", 130),  # Ctrl-C
        ([("group", signal.SIGINT), ("group", signal.SIGINT)], "SIGINT", 130),  # twice
        ([("parent", signal.SIGINT)], "SIGINT", 130),  # the parent alone
    ],
    ids=["sigterm", "ctrl-c", "ctrl-c-twice", "sigint-to-the-parent"],
)
def test_a_signal_stops_every_worker_and_prints_the_finished_trials(
    tmp_path: Path, send: list[tuple[str, int]], name: str, expected: int
) -> None:
    code, out, err = _stop_study(tmp_path, send)
    _check_stopped(code, out, err, name, expected)
    assert not (tmp_path / "results" / "table.txt").exists()
