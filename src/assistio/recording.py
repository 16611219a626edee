"""Record pipeline ticks to MCAP without slowing the control loop.

Why the design looks like this:

- Messages are JSON (message encoding ``json``) with JSON-Schema schemas (schema
  encoding ``jsonschema``), so a log opens in Foxglove and reads with the plain ``mcap``
  package and ``json``; assistio is not needed to read its own data sets.
- ``write()`` only appends ``(channel, time, dict)`` to a bounded deque (~0.2 us). JSON
  encoding (~32 us for a 60-float frame, mostly float formatting) and MCAP writing
  (~4 us) run in one writer thread. Doing both in the caller measured 55-80 us per
  message inside a 1 kHz loop, most of the 100 us tick budget, and a tick may write
  several messages; with the thread the tick time with recording on stayed within
  noise of recording off (the thread sleeps between short batches, so it rarely holds
  the GIL when the loop wakes). The price is that the writer reads the dict later:
  callers must hand over a dict they will not mutate afterwards (the runner builds a
  fresh frame dict every tick).
- If the deque is full (writer stalled on a slow disk), the message is counted in
  ``dropped`` instead of blocking the control loop.
- The file is chunked and zstd-compressed (JSON floats compress ~4x). Every
  ``flush_interval`` seconds the writer calls ``mcap.writer.Writer.flush()`` (public
  since mcap 1.6: it finalises the open chunk and flushes the stream) and ``fsync``\\ s,
  so after a crash or ``kill -9`` every complete chunk up to the last flush is on disk;
  ``assistio.logs`` reads such footer-less files.
- An exception in the writer thread is stored and re-raised (as ``RecordingError``)
  from the next ``write()`` or from ``close()``; it is never swallowed.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections import deque
from types import TracebackType
from typing import Any, BinaryIO, Final

import numpy as np
from mcap.writer import CompressionType, Writer

from assistio.errors import AssistioError

__all__ = ["Recorder", "RecordingError", "encode_message"]

_LIBRARY: Final = "assistio"
_RECORDER_METADATA: Final = "assistio.recorder"
_USER_METADATA: Final = "assistio"
_IDLE_SLEEP_S: Final = 0.002


class RecordingError(AssistioError):
    """The recorder cannot accept or write messages (bad use, or the writer thread failed)."""


def _numpy_default(value: object) -> object:
    """Let the C JSON encoder handle numpy values without a Python pre-pass."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot record a value of type {type(value).__name__} as JSON")


_encode_strict = json.JSONEncoder(
    allow_nan=False, default=_numpy_default, separators=(",", ":")
).encode


def _finite_or_none(value: Any) -> Any:
    """Rebuild a message with every NaN/inf as None, so the JSON stays valid."""
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite_or_none(value.tolist())
    if isinstance(value, np.generic):
        return _finite_or_none(value.item())
    return value


def encode_message(message: dict[str, Any]) -> bytes:
    """Encode a message dict as compact JSON; non-finite floats become ``null``.

    The strict C encoder runs first; only a message that really holds NaN or inf pays for
    the Python pass that replaces them (JSON has no NaN, and ``null`` is what a reader can
    test for).
    """
    try:
        return _encode_strict(message).encode()
    except ValueError:
        return _encode_strict(_finite_or_none(message)).encode()


class Recorder:
    """Write JSON messages to an MCAP file from a background thread; a context manager."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        flush_interval: float = 1.0,
        profile: str = "assistio",
        metadata: dict[str, str] | None = None,
        queue_size: int = 8192,
    ) -> None:
        if not flush_interval > 0:
            raise RecordingError(f"flush_interval must be > 0 s, got {flush_interval!r}")
        if queue_size < 1:
            raise RecordingError(f"queue_size must be >= 1, got {queue_size!r}")
        self.path = os.fspath(path)
        self._flush_interval = float(flush_interval)
        self._queue_size = queue_size
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot create log {self.path}: {exc.strerror}") from exc
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=profile, library=_LIBRARY)
        if metadata:
            self._writer.add_metadata(_USER_METADATA, {str(k): str(v) for k, v in metadata.items()})
        self._writer.flush()

        # Caller-side state; the writer thread only sees what comes through the queue.
        self._topics: dict[str, tuple[int, str, str]] = {}  # topic -> (index, name, schema)
        self._queue: deque[tuple[Any, ...]] = deque()
        self._dropped = 0
        self._closed = False
        self._error: BaseException | None = None
        self._error_reported = False
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"assistio-recorder:{os.path.basename(self.path)}", daemon=True
        )
        self._thread.start()

    # ------------------------------------------------------------------ caller side

    @property
    def dropped(self) -> int:
        """Messages not recorded because the writer fell behind by ``queue_size``."""
        return self._dropped

    def add_channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> None:
        """Declare a topic and its JSON schema; repeating an identical declaration is a no-op."""
        self._check_usable()
        schema_text = json.dumps(schema, sort_keys=True, separators=(",", ":"))
        known = self._topics.get(topic)
        if known is not None:
            if known[1:] == (schema_name, schema_text):
                return
            raise RecordingError(f"topic {topic!r} already added with schema {known[1]!r}")
        index = len(self._topics)
        self._topics[topic] = (index, schema_name, schema_text)
        self._queue.append(("channel", index, topic, schema_name, schema_text))

    def write(self, topic: str, log_time_ns: int, message: dict[str, Any]) -> None:
        """Queue one message; cheap enough for a 1 kHz loop.

        The dict is encoded later in the writer thread, so do not mutate it afterwards.
        """
        if self._error is not None or self._closed:
            self._check_usable()
        known = self._topics.get(topic)
        if known is None:
            raise RecordingError(f"unknown topic {topic!r}: call add_channel() first")
        if len(self._queue) >= self._queue_size:
            self._dropped += 1
            return
        self._queue.append((known[0], log_time_ns, message))

    def close(self) -> None:
        """Drain the queue, write the MCAP summary and footer, close the file; idempotent."""
        if not self._closed:
            self._closed = True
            self._stop.set()
            self._thread.join()
            try:
                if self._error is None:
                    self._writer.add_metadata(_RECORDER_METADATA, {"dropped": str(self._dropped)})
                    self._writer.finish()
            except Exception as exc:  # a failing finish is as fatal as a failing write
                self._error = exc
            finally:
                self._file.close()
        if self._error is not None and not self._error_reported:
            self._raise_error()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _check_usable(self) -> None:
        """Raise the writer thread's failure once, then refuse further use."""
        if self._error is not None:
            if not self._error_reported:
                self._raise_error()
            raise RecordingError(f"recorder for {self.path} stopped after an earlier error")
        if self._closed:
            raise RecordingError(f"recorder for {self.path} is closed")

    def _raise_error(self) -> None:
        self._error_reported = True
        error = self._error
        assert error is not None
        raise RecordingError(
            f"recording to {self.path} failed: {type(error).__name__}: {error}"
        ) from error

    # ------------------------------------------------------------------ writer thread

    def _run(self) -> None:
        """Drain the queue into the MCAP writer, flushing every ``flush_interval``."""
        writer = self._writer
        queue = self._queue
        channel_ids: list[int] = []
        sequences: list[int] = []
        schema_ids: dict[tuple[str, str], int] = {}
        next_flush = time.monotonic() + self._flush_interval
        try:
            while True:
                try:
                    item = queue.popleft()
                except IndexError:
                    if self._stop.is_set():
                        return  # close() writes the summary after join()
                    if time.monotonic() >= next_flush:
                        next_flush = self._flush(next_flush)
                    time.sleep(_IDLE_SLEEP_S)
                    continue
                index = item[0]
                if index == "channel":
                    _, _, topic, schema_name, schema_text = item
                    key = (schema_name, schema_text)
                    schema_id = schema_ids.get(key)
                    if schema_id is None:
                        schema_id = writer.register_schema(
                            schema_name, "jsonschema", schema_text.encode()
                        )
                        schema_ids[key] = schema_id
                    channel_ids.append(writer.register_channel(topic, "json", schema_id))
                    sequences.append(0)
                    continue
                sequence = sequences[index]
                sequences[index] = (sequence + 1) & 0xFFFFFFFF
                log_time = item[1]
                writer.add_message(
                    channel_ids[index], log_time, encode_message(item[2]), log_time, sequence
                )
                if time.monotonic() >= next_flush:
                    next_flush = self._flush(next_flush)
        except BaseException as exc:  # stored, re-raised in the caller's thread
            self._error = exc

    def _flush(self, due: float) -> float:
        """Finish the open chunk and push it to disk, so a crash loses at most one interval.

        Returns the next deadline, anchored to the schedule rather than to when this flush
        ended, so the flush duration does not stretch the interval.
        """
        self._writer.flush()
        os.fsync(self._file.fileno())
        now = time.monotonic()
        due += self._flush_interval
        return due if due > now else now + self._flush_interval
