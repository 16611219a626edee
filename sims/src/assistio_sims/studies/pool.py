"""Items run in worker processes that a signal stops: no orphan, no ignored SIGTERM.

Items run in fresh interpreters (started, not forked: the parent may hold torch and
threads), one after another in each of `workers`, each worker in a process group of its
own, so a terminal's Ctrl-C reaches the parent only and the parent owns the cancel. On
SIGINT or SIGTERM it starts nothing more, sends SIGTERM to every worker by pid (a trial
in a worker then stops as a plain run does, between two ticks, and closes its devices),
waits for them and raises `Stopped`. A second signal, or a worker still alive `grace_s`
later, gets SIGKILL. A worker whose parent dies without stopping it (its stdin closes
while it still owes an answer) sends itself SIGTERM.

No multiprocessing machinery is involved, so no resource tracker outlives a stop.
"""

from __future__ import annotations

import os
import pickle
import queue
import selectors
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from typing import Any, BinaryIO, TypeVar

from assistio.errors import AssistioError
from assistio.signals import handled
from assistio.study import Stopped

T = TypeVar("T")
R = TypeVar("R")

_SERVE = "from assistio_sims.studies.pool import serve; serve()"
_POLL_S = 0.1
_LENGTH = struct.Struct(">Q")  # each reply is a pickle after its length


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
    by name (a module-level function) and items and results picklable. A worker takes
    one item after another, so an interpreter starts once per worker, not per item. An
    exception in a worker is raised here once the other workers are stopped.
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
                    worker = _Worker.start(function)
                    worker.submit(*pending.pop())
                    live[worker.fd] = worker
                    selector.register(worker.fd, selectors.EVENT_READ)
                for key, _ in selector.select(_POLL_S):
                    worker = live[key.fd]
                    replies, open_ = worker.read()
                    for index, reply in replies:
                        results[index] = _result(reply)
                        if on_result is not None:
                            on_result(index, results[index])
                        if pending and not signals:
                            worker.submit(*pending.pop())
                        else:
                            worker.finish()  # no more work: it exits at the end of its input
                    if not open_:
                        selector.unregister(worker.fd)
                        del live[worker.fd]
                        worker.reap(signals)
            if signals:  # one that came as the last item ended
                raise Stopped(signals[0])
        finally:
            _stop(list(live.values()), signals, grace_s)
    return [results[i] for i in range(len(items))]


@dataclass(slots=True)
class _Worker:
    process: subprocess.Popen[bytes]
    function: Callable[[Any], Any]
    index: int | None = None  # the item it works on
    output: bytearray = field(default_factory=bytearray)

    @classmethod
    def start(cls, function: Callable[[Any], Any]) -> _Worker:
        process = subprocess.Popen([sys.executable, "-c", _SERVE], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, process_group=0)  # fmt: skip
        assert process.stdin is not None and process.stdout is not None
        worker = cls(process, function)
        os.set_blocking(worker.fd, False)
        worker._send(sys.path)
        return worker

    @property
    def fd(self) -> int:
        assert self.process.stdout is not None
        return self.process.stdout.fileno()

    def submit(self, index: int, item: Any) -> None:
        self.index = index
        self._send((self.function, item))

    def finish(self) -> None:
        """Close its input: an idle worker then exits; stdin's end tells it we are done."""
        self.index = None
        _close_input(self.process)

    def _send(self, value: Any) -> None:
        assert self.process.stdin is not None
        with suppress(BrokenPipeError):  # it died at once: reap() says so
            self.process.stdin.write(pickle.dumps(value))
            self.process.stdin.flush()

    def read(self) -> tuple[list[tuple[int, bytes]], bool]:
        """The replies complete so far, each with its item's index, and whether the worker
        still has its end open."""
        chunk = os.read(self.fd, 1 << 16)
        self.output += chunk
        replies = []
        while len(self.output) >= _LENGTH.size:
            (size,) = _LENGTH.unpack_from(self.output)
            if len(self.output) < _LENGTH.size + size:
                break
            reply = bytes(self.output[_LENGTH.size : _LENGTH.size + size])
            del self.output[: _LENGTH.size + size]
            assert self.index is not None
            replies.append((self.index, reply))
        return replies, bool(chunk)

    def reap(self, signals: list[int]) -> None:
        """Wait for it; a worker gone with an item unanswered is an error (or the stop)."""
        code = self.process.wait()
        _close(self.process)
        if self.index is None:
            return
        if signals:  # a Ctrl-C reaches a worker still being started, before its own group
            raise Stopped(signals[0])
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
        raise WorkerError(f"worker {self.process.pid} for item {self.index} ended ({how}) "
                          "without a result")  # fmt: skip


def _result(reply: bytes) -> Any:
    """The worker's return value, or its exception raised here with the remote traceback."""
    ok, value, remote = pickle.loads(reply)
    if not ok:
        raise value from RemoteTraceback(remote)
    return value


def _stop(workers: list[_Worker], signals: list[int], grace_s: float) -> None:
    """SIGTERM to every worker, SIGKILL after `grace_s` or on a second signal; reap all.

    Their input is closed too: a trial that handles SIGTERM ends with a result, and its
    worker must then find no more work rather than wait for it.
    """
    for worker in workers:
        _close_input(worker.process)
        worker.process.terminate()
    deadline = time.monotonic() + grace_s
    for worker in workers:
        while worker.process.poll() is None:
            if len(signals) > 1 or time.monotonic() > deadline:
                worker.process.kill()
            with suppress(subprocess.TimeoutExpired):
                worker.process.wait(_POLL_S)
        _close(worker.process)


def _close_input(process: subprocess.Popen[bytes]) -> None:
    if process.stdin is not None and not process.stdin.closed:
        with suppress(BrokenPipeError):
            process.stdin.close()


def _close(process: subprocess.Popen[bytes]) -> None:
    _close_input(process)
    if process.stdout is not None:
        process.stdout.close()


@contextmanager
def _recording(signals: list[int]) -> Iterator[None]:
    """While the block runs, SIGINT and SIGTERM are appended to `signals` (main thread)."""
    with handled(signals.append):
        yield


# --- the worker side --------------------------------------------------------------------


def serve() -> None:
    """A worker: read the parent's path, then one call after another from stdin, answering
    each on stdout; exit at the end of stdin."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # never inherit an ignored SIGTERM
    answer = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints must not corrupt it
    # Unbuffered, on a descriptor of its own: a daemon thread blocked in a read must not
    # hold a buffer's lock at exit, and nothing may be read ahead of the thread.
    stream = os.fdopen(os.dup(sys.stdin.fileno()), "rb", buffering=0)
    sys.path[:] = pickle.load(stream)
    requests: queue.SimpleQueue[Any] = queue.SimpleQueue()
    inbox = _Inbox(requests)
    threading.Thread(target=inbox.read, args=(stream,), daemon=True).start()
    while (request := requests.get()) is not None:
        function, item = request
        try:
            reply = pickle.dumps((True, function(item), None))
        except Exception as exc:  # raised again in the parent
            remote = "".join(traceback.format_exception(exc))
            try:
                reply = pickle.dumps((False, exc, remote))
            except Exception:
                reply = pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}"),
                                      remote))  # fmt: skip
        inbox.answered += 1
        with suppress(BrokenPipeError):
            answer.write(_LENGTH.pack(len(reply)) + reply)
            answer.flush()


class _Inbox:
    """Reads the parent's requests into a queue. The parent closes stdin only once every
    answer is in: its end with a request unanswered means the parent is gone, and the
    worker stops itself (SIGTERM) rather than finish work nobody will collect."""

    def __init__(self, requests: queue.SimpleQueue[Any]) -> None:
        self.requests = requests
        self.received = 0
        self.answered = 0

    def read(self, stream: BinaryIO) -> None:
        while True:
            try:
                request = pickle.load(stream)
            except EOFError:
                break
            self.received += 1
            self.requests.put(request)
        if self.received > self.answered:
            os.kill(os.getpid(), signal.SIGTERM)
        self.requests.put(None)
