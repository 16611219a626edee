"""Signal a command line as a person would and check that none of its processes is left.

`stop_when` runs a command as a process of its own session, waits for a line of its
output, sends the signals (to the process, or to its group as a terminal's Ctrl-C does)
and asserts that no process of its tree outlives it, at its exit or 5 s later. The tree
is read from /proc, so the tests that use it skip where there is none.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest

#: Mark a module that uses `stop_when` with this.
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
#: How long after its exit nothing of the tree may be left (issue 13).
LINGER_S = 5.0


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a process, or None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0], int(fields[19])


def descendants(root: int) -> set[tuple[int, int]]:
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


def alive(process: tuple[int, int]) -> bool:
    """Whether (pid, start time) still runs: not gone, not a zombie, not a reused pid."""
    stat = _stat(process[0])
    return stat is not None and stat[2] == process[1] and stat[1] != "Z"


@contextmanager
def watched(process: subprocess.Popen[str]) -> Iterator[set[tuple[int, int]]]:
    """Every process seen below `process` while it runs (a worker orphaned by a stop
    would leave the tree; it was seen before)."""
    seen: set[tuple[int, int]] = set()
    done = threading.Event()

    def watch() -> None:
        while not done.is_set() and process.poll() is None:
            seen.update(descendants(process.pid))
            done.wait(0.05)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield seen
    finally:
        done.set()
        thread.join()


def stop_when(command: Sequence[str], ready: re.Pattern[str],
              send: Sequence[tuple[str, int]]) -> tuple[int, list[str], str]:  # fmt: skip
    """Run `command`, wait for a stdout line matching `ready`, send each (how, signal) of
    `send` ("group": to its process group, as a terminal does; else to the process),
    and check that nothing of its tree is left when it exits and `LINGER_S` later.

    Returns its exit code, its stdout lines and its stderr.
    """
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)  # fmt: skip
    assert child.stdout is not None and child.stderr is not None
    lines: queue.Queue[str | None] = queue.Queue()
    err: list[str] = []

    def read_out() -> None:
        assert child.stdout is not None
        for line in child.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    def read_err() -> None:
        assert child.stderr is not None
        err.append(child.stderr.read())

    readers = [threading.Thread(target=read_out, daemon=True),
               threading.Thread(target=read_err, daemon=True)]  # fmt: skip
    for reader in readers:
        reader.start()
    out: list[str] = []
    seen: set[tuple[int, int]] = set()
    try:
        with watched(child) as seen:
            while not any(ready.match(line) for line in out):
                line = lines.get(timeout=300)
                assert line is not None, f"it ended before it was ready: {out}"
                out.append(line)
            assert child.poll() is None, "it ended before it was signalled"
            for how, signum in send:
                if how == "group":  # Ctrl-C in a terminal
                    os.killpg(child.pid, signum)
                else:
                    os.kill(child.pid, signum)
            code = child.wait(timeout=120)
        # The parent reaps its workers before it exits: none may outlive it, not even
        # for the 5 s after which the issue asks that nothing be left.
        assert seen, "no worker was ever seen: the test watched nothing"
        at_exit = sorted(pid for pid, start in seen if alive((pid, start)))
        time.sleep(LINGER_S)
        later = sorted(pid for pid, start in seen if alive((pid, start)))
        assert (at_exit, later) == ([], []), f"left at exit: {at_exit}, 5 s later: {later}"
        for reader in readers:
            reader.join(timeout=30)
        while (line := lines.get(timeout=5)) is not None:
            out.append(line)
    finally:  # a failed check leaves nothing behind either
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
        for pid, start in seen:
            if alive((pid, start)):
                os.kill(pid, signal.SIGKILL)
    return code, out, "".join(err)
