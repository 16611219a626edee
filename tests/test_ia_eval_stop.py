"""`assistio-sims ia-eval --jobs 2` stopped by SIGTERM.

Three quick users (short sessions, a tiny model trained one epoch), two at a time: once
one has finished, SIGTERM goes to the parent, and a person sees the finished user's
table, one "stopped" line and exit code 143, and no worker or resource tracker is left.
Ctrl-C (SIGINT to the whole group) goes through the same pool: tests/test_study_stop.py.
"""

from __future__ import annotations

import re
import signal
import sys

import pytest
from process_tree import needs_proc, stop_when

IA_EVAL = [sys.executable, "-m", "assistio_sims.cli", "ia-eval", "--quick", "--severity",
           "mild", "--seeds", "3", "--epochs", "1", "--jobs", "2"]  # fmt: skip
USER_LINE = re.compile(r"^  mild seed (\d): std [0-9.]+ %, IA [0-9.]+ %, trained in \d+ s$")

pytestmark = [pytest.mark.slow, needs_proc]


def test_sigterm_stops_every_worker_and_prints_the_users_that_finished() -> None:
    pytest.importorskip("torch")
    code, out, err = stop_when(IA_EVAL, USER_LINE, [("parent", signal.SIGTERM)])
    assert code == 143, err
    [message] = err.strip().splitlines()
    match = re.fullmatch(r"assistio-sims: stopped: interrupted by SIGTERM "
                         r"\((\d) of 3 users finished\)", message)  # fmt: skip
    assert match is not None, message
    finished = [int(m.group(1)) for line in out if (m := USER_LINE.match(line))]
    assert 1 <= len(finished) == int(match.group(1)) < 3
    # The table of those who finished, in the order they were asked for, and no more.
    rows = [line.split()[:2] for line in out if line.startswith("mild ")]
    assert rows == [["mild", str(seed)] for seed in sorted(finished)] + [["mild", "mean"]]
    assert sum(line.startswith("severity  seed") for line in out) == 1
    assert not any(line.startswith("total ") for line in out)  # the full run's end
