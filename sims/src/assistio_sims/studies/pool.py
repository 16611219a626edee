"""Items run in worker processes that a signal stops: no orphan, no ignored SIGTERM.

Each item runs in a fresh interpreter of its own (started, not forked: the parent may
hold torch and threads), in a process group of its own, so a terminal's Ctrl-C reaches
the parent only and the parent owns the cancel. On SIGINT or SIGTERM it starts nothing
more, sends SIGTERM to every worker by pid (a trial in a worker then stops as a plain
run does, between two ticks, and closes its devices), waits for them and raises
`Stopped`. A second signal, or a worker still alive `grace_s` later, gets SIGKILL. A
worker whose parent dies without stopping it (its stdin closes) sends itself SIGTERM.

No multiprocessing machinery is involved, so no resource tracker outlives a stop.
"""

from __future__ import annotations

import os
import pickle
import selectors
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from typing import Any, TypeVar

from assistio.errors import AssistioError
from assistio.signals import handled
from assistio.study import Stopped

T = TypeVar("T")
R = TypeVar("R")

_SERVE = "from assistio_sims.studies.pool import serve; serve()"
_POLL_S = 0.1


class WorkerError(AssistioError):
    """A worker ended without a result (killed from outside, out of memory, ...)."""


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker, as its `__cause__`."""

    def __str__(self) -> str:
        return str(self.args[0])


def run_all(
    function: Callable[[T], R],
    items: Sequence[T],
    workers: int,
    *,
    on_result: Callable[[int, R], None] | None = None,
    grace_s: float = 10.0,
) -> list[R]:
    """`function(item)` for every item, `workers` processes at a time, in the items' order.

    `on_result(index, result)` is called as each item ends. `function` must be importable
    by name (a module-level function) and items and results picklable. An exception in a
    worker is raised here once the other workers are stopped.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    results: dict[int, R] = {}
    pending = list(enumerate(items))[::-1]
    live: dict[int, _Worker] = {}
    signals: list[int] = []
    with _recording(signals), selectors.DefaultSelector() as selector:
        try:
            while pending or live:
                if signals:
                    raise Stopped(signals[0])
                while pending and len(live) < workers:
                    index, item = pending.pop()
                    worker = _Worker.start(index, function, item)
                    live[worker.fd] = worker
                    selector.register(worker.fd, selectors.EVENT_READ)
                for key, _ in selector.select(_POLL_S):
                    worker = live[key.fd]
                    if worker.read():
                        continue
                    selector.unregister(worker.fd)
                    del live[worker.fd]
                    results[worker.index] = _result(worker, signals)
                    if on_result is not None:
                        on_result(worker.index, results[worker.index])
            if signals:  # one that came as the last item ended
                raise Stopped(signals[0])
        finally:
            _stop(list(live.values()), signals, grace_s)
    return [results[i] for i in range(len(items))]


@dataclass(slots=True)
class _Worker:
    index: int
    process: subprocess.Popen[bytes]
    output: bytearray = field(default_factory=bytearray)

    @classmethod
    def start(cls, index: int, function: Callable[[Any], Any], item: Any) -> _Worker:
        process = subprocess.Popen([sys.executable, "-c", _SERVE], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, process_group=0)  # fmt: skip
        assert process.stdin is not None and process.stdout is not None
        worker = cls(index, process)
        os.set_blocking(worker.fd, False)
        with suppress(BrokenPipeError):  # it died at once: result() says so
            process.stdin.write(pickle.dumps(sys.path))
            process.stdin.write(pickle.dumps((function, item)))
            process.stdin.flush()  # stdin stays open: its end tells the worker we are gone
        return worker

    @property
    def fd(self) -> int:
        assert self.process.stdout is not None
        return self.process.stdout.fileno()

    def read(self) -> bool:
        """Take what the worker wrote; False once it closed its end."""
        chunk = os.read(self.fd, 1 << 16)
        self.output += chunk
        return bool(chunk)

    def result(self) -> Any:
        code = self.process.wait()
        _close(self.process)
        if not self.output:
            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
            raise WorkerError(f"worker {self.process.pid} for item {self.index} ended "
                              f"({how}) without a result")  # fmt: skip
        ok, value, remote = pickle.loads(self.output)
        if not ok:
            raise value from RemoteTraceback(remote)
        return value


def _result(worker: _Worker, signals: list[int]) -> Any:
    """The worker's result; its death during a stop is the stop (a Ctrl-C reaches a worker
    still being started, before it has a process group of its own)."""
    try:
        return worker.result()
    except WorkerError:
        if signals:
            raise Stopped(signals[0]) from None
        raise


def _stop(workers: list[_Worker], signals: list[int], grace_s: float) -> None:
    """SIGTERM to every worker, SIGKILL after `grace_s` or on a second signal; reap all."""
    for worker in workers:
        worker.process.terminate()
    deadline = time.monotonic() + grace_s
    for worker in workers:
        while worker.process.poll() is None:
            if len(signals) > 1 or time.monotonic() > deadline:
                worker.process.kill()
            with suppress(subprocess.TimeoutExpired):
                worker.process.wait(_POLL_S)
        _close(worker.process)


def _close(process: subprocess.Popen[bytes]) -> None:
    for pipe in (process.stdin, process.stdout):
        if pipe is not None:
            with suppress(BrokenPipeError):
                pipe.close()


@contextmanager
def _recording(signals: list[int]) -> Iterator[None]:
    """While the block runs, SIGINT and SIGTERM are appended to `signals` (main thread)."""
    with handled(signals.append):
        yield


# --- the worker side --------------------------------------------------------------------


def serve() -> None:
    """A worker: read the parent's path and one call from stdin, answer on stdout."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # never inherit an ignored SIGTERM
    answer = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints must not corrupt it
    request = sys.stdin.buffer
    sys.path[:] = pickle.load(request)
    function, item = pickle.load(request)
    threading.Thread(target=_stop_when_orphaned, args=(request.fileno(),), daemon=True).start()
    try:
        reply = pickle.dumps((True, function(item), None))
    except Exception as exc:  # raised again in the parent
        remote = "".join(traceback.format_exception(exc))
        try:
            reply = pickle.dumps((False, exc, remote))
        except Exception:
            reply = pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}"), remote))
    with suppress(BrokenPipeError):
        answer.write(reply)
        answer.close()


def _stop_when_orphaned(fd: int) -> None:
    # The parent writes nothing after the call: the end of the file means it is gone. The
    # raw descriptor, not sys.stdin: a daemon thread must not hold a buffer's lock at exit.
    while os.read(fd, 1 << 12):
        pass
    os.kill(os.getpid(), signal.SIGTERM)
