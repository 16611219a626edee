"""`assistio-sims ia-eval` stopped by a signal: with workers, and in its own process.

With `--jobs 2`, three quick users (short sessions, a tiny model trained one epoch), two
at a time: once one has finished, SIGTERM goes to the parent, and a person sees the
finished user's table, one "stopped" line and exit code 143, and no worker or resource
tracker is left. Ctrl-C (SIGINT to the whole group) goes through the same pool:
tests/test_study_stop.py. With one job the users are evaluated in the process itself,
here made instant.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import time

import numpy as np
import pytest
from process_tree import needs_proc, stop_when

from assistio.usermodel.evaluation import ConfidenceTable, Evaluation
from assistio_sims import cli, ia_eval

IA_EVAL = [sys.executable, "-m", "assistio_sims.cli", "ia-eval", "--quick", "--severity",
           "mild", "--seeds", "3", "--epochs", "1", "--jobs", "2"]  # fmt: skip
USER_LINE = re.compile(r"^  mild seed (\d): std [0-9.]+ %, IA [0-9.]+ %, trained in \d+ s$")


@pytest.mark.slow
@needs_proc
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


def _instant_then_interrupted(job: ia_eval._Job) -> ia_eval.PersonResult:
    """User 0 at once; SIGINT, as Ctrl-C, while evaluating any other."""
    severity, seed = job[0], job[1]
    if seed > 0:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(30)  # the handler raises before this ends
        raise AssertionError("SIGINT did not stop the evaluation")
    table = ConfidenceTable(("hard-puff",), np.array([[9, 0, 0, 1]]))
    return ia_eval.PersonResult(severity, seed, Evaluation(10, 0.8, 0.9, 0.1, table), 2, 1.0)


def test_one_job_stopped_in_process_prints_who_finished_and_exits_130(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(ia_eval, "_evaluate_job", _instant_then_interrupted)
    before = signal.getsignal(signal.SIGINT)
    assert cli.main(["ia-eval", "--severity", "mild", "--seeds", "3"]) == 130
    assert signal.getsignal(signal.SIGINT) is before
    out, err = capsys.readouterr()
    assert err == "assistio-sims: stopped: interrupted by SIGINT (1 of 3 users finished)\n"
    lines = out.splitlines()
    assert "  mild seed 0: std 80.0 %, IA 90.0 %, trained in 1 s" in lines
    rows = [line.split()[:4] for line in lines if line.startswith("mild ")]
    assert rows == [["mild", "0", "80.0%", "90.0%"], ["mild", "mean", "80.0%", "90.0%"]]
    assert not any(line.startswith("total ") for line in lines)
