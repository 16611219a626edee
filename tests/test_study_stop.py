"""`assistio run` of a study stopped by SIGTERM, by Ctrl-C, and by Ctrl-C twice.

Each test runs a tiny two-job study (Std-Map only, four users, 3 s trials on the
simulated clock) as a process of its own session, waits until a trial has finished,
signals, and then checks what a person would see: the one-line "stopped" message, the
README's exit code, the table of the trials that finished, and no process of the
study's tree left 5 s after it exited. Ctrl-C is a SIGINT to the whole process group,
as a terminal sends it.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

QUICK = Path(__file__).resolve().parents[1] / "sims" / "studies" / "ia-map-adl-quick.toml"
#: `assistio` as its console script runs it, without depending on PATH.
ASSISTIO = [sys.executable, "-m", "assistio.cli"]
TRIAL_LINE = re.compile(r"^    Std-Map mild-\d: timeout, ")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc"),
]


def _tiny_study(tmp_path: Path) -> Path:
    text = QUICK.read_text()
    text = re.sub(r'out_dir = "[^"]*"', f'out_dir = "{tmp_path / "results"}"', text)
    text = re.sub(r"^time_limit = [0-9.]+", "time_limit = 3.0", text, count=1, flags=re.M)
    text = text.replace("seeds = [0]", 'seeds = [0, 1, 2, 3]\nconditions = ["std-map"]')
    assert 'conditions = ["std-map"]' in text and "jobs = 2" in text
    path = tmp_path / "tiny-study.toml"
    path.write_text(text)
    return path


# --- the process tree, from /proc ------------------------------------------------------


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a process, or None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0], int(fields[19])


def _descendants(root: int) -> set[tuple[int, int]]:
    """(pid, start time) of every process below `root`."""
    children: dict[int, list[tuple[int, int]]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) is not None:
            children.setdefault(stat[0], []).append((int(entry.name), stat[2]))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child[0])
    return found


def _alive(process: tuple[int, int]) -> bool:
    stat = _stat(process[0])
    return stat is not None and stat[2] == process[1] and stat[1] != "Z"


@contextmanager
def _watched(process: subprocess.Popen[str]) -> Iterator[set[tuple[int, int]]]:
    """Every process seen below `process` while it runs (a worker orphaned by a stop
    would leave the tree; it was seen before)."""
    seen: set[tuple[int, int]] = set()
    done = threading.Event()

    def watch() -> None:
        while not done.is_set() and process.poll() is None:
            seen.update(_descendants(process.pid))
            done.wait(0.05)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield seen
    finally:
        done.set()
        thread.join()


# --- one stopped run --------------------------------------------------------------------


def _stop_study(tmp_path: Path, send: list[tuple[str, int]]) -> tuple[int, list[str], str]:
    """Run the tiny study, wait for a finished trial, send the signals, check that nothing
    of it is left when it exits and 5 s later; its exit code, stdout lines and stderr."""
    study = subprocess.Popen([*ASSISTIO, "run", "--quiet", str(_tiny_study(tmp_path))],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)  # fmt: skip
    assert study.stdout is not None and study.stderr is not None
    lines: queue.Queue[str | None] = queue.Queue()
    err: list[str] = []

    def read_out() -> None:
        assert study.stdout is not None
        for line in study.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    readers = [threading.Thread(target=read_out, daemon=True),
               threading.Thread(target=lambda: err.append(study.stderr.read()),  # type: ignore[union-attr]
                                daemon=True)]  # fmt: skip
    for reader in readers:
        reader.start()
    out: list[str] = []
    try:
        with _watched(study) as seen:
            while not any(TRIAL_LINE.match(line) for line in out):
                line = lines.get(timeout=300)
                assert line is not None, f"the study ended before a trial did: {out}"
                out.append(line)
            assert study.poll() is None, "the study ended before it was signalled"
            for how, signum in send:
                if how == "group":  # Ctrl-C in a terminal
                    os.killpg(study.pid, signum)
                else:
                    os.kill(study.pid, signum)
            code = study.wait(timeout=120)
        # The parent reaps its workers before it exits: none may outlive it, not even
        # for the 5 s after which the issue asks that nothing be left.
        assert seen, "no worker was ever seen: the test watched nothing"
        at_exit = sorted(pid for pid, start in seen if _alive((pid, start)))
        time.sleep(5.0)
        later = sorted(pid for pid, start in seen if _alive((pid, start)))
        assert (at_exit, later) == ([], []), f"left at exit: {at_exit}, 5 s later: {later}"
        for reader in readers:
            reader.join(timeout=30)
        while (line := lines.get(timeout=5)) is not None:
            out.append(line)
    finally:
        if study.poll() is None:
            os.killpg(study.pid, signal.SIGKILL)
            study.wait()
    return code, out, "".join(err)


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
