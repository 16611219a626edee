"""The study worker pool: results in order, errors raised in the parent, no orphan.

The signal behaviour of a whole study (`assistio run` stopped by SIGINT / SIGTERM) is in
tests/test_study_stop.py; here the pool's own contract, with tiny functions.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time

import pytest

from assistio_sims.studies import pool
from fixtures import work


def test_every_item_runs_and_results_keep_the_items_order() -> None:
    seen: list[tuple[int, int]] = []
    results = pool.run_all(work.square, [3, 1, 4, 1, 5], 2,
                           on_result=lambda i, r: seen.append((i, r)))  # fmt: skip
    assert results == [9, 1, 16, 1, 25]
    assert sorted(seen) == [(0, 9), (1, 1), (2, 16), (3, 1), (4, 25)]


def test_each_worker_takes_item_after_item_in_one_interpreter() -> None:
    pids = pool.run_all(work.process_id, range(6), 2)
    assert len(set(pids)) == 2 and os.getpid() not in pids


def test_no_items_start_no_worker_and_zero_workers_is_refused() -> None:
    assert pool.run_all(work.square, [], 3) == []
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        pool.run_all(work.square, [1], 0)


def test_an_exception_in_a_worker_is_raised_in_the_parent_with_its_traceback() -> None:
    with pytest.raises(ValueError, match="bad item 2") as err:
        pool.run_all(work.fail, [2], 1)
    assert isinstance(err.value.__cause__, pool.RemoteTraceback)
    assert "in fail" in str(err.value.__cause__)


def test_a_worker_that_dies_without_a_result_is_a_named_error() -> None:
    with pytest.raises(pool.WorkerError, match=r"for item 0 ended \(exit 3\) without a result"):
        pool.run_all(work.die, [3], 1)


def test_a_worker_whose_parent_goes_away_stops_itself_with_sigterm() -> None:
    worker = subprocess.Popen([sys.executable, "-c", pool._SERVE], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE)  # fmt: skip
    assert worker.stdin is not None
    worker.stdin.write(pickle.dumps(sys.path) + pickle.dumps((work.stubborn, 600.0)))
    worker.stdin.flush()
    time.sleep(0.5)  # whether it is still starting or already asleep: both must end
    worker.stdin.close()  # as when the parent dies
    try:
        assert worker.wait(timeout=60) == -signal.SIGTERM
    finally:
        worker.kill()
        worker.wait()
        assert worker.stdout is not None
        worker.stdout.close()
