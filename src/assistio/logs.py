"""Read and summarise assistio MCAP logs, including logs cut short by a crash.

Records are read in file order with the ``mcap`` package's ``StreamReader`` (chunk CRCs
checked), not with ``make_reader``: on a file without footer (the process was killed,
the machine lost power) its seeking reader looks for the summary at the end of the file
and raises before yielding a single message. Streaming from the start recovers every
whole chunk, that is everything up to the recorder's last flush (at most
``flush_interval`` before the crash), and the summary says ``complete=False``.

Reading a crashed log with the plain ``mcap`` package (no assistio) works the same way::

    import json
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels = {}
    with open("run.mcap", "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    print(channels[record.channel_id], record.log_time, json.loads(record.data))
        except Exception:  # EndOfFile, or a CRC/zstd error from the last partial chunk
            pass

The ``validate_crcs=True`` matters: ``StreamReader`` reads a record cut short from the
bytes that are there, and only the CRC tells the last partial chunk from a whole one
(this module also makes such a short read end the stream). A complete log (footer
present) reads normally with ``make_reader``.

A missing file, or one that is not MCAP, raises :class:`LogError` (an ``AssistioError``)
with a one-line message.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO, Final

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Footer, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from zstandard import ZstdError

from assistio.errors import AssistioError

__all__ = [
    "ChannelSummary",
    "LogError",
    "LogSummary",
    "format_summary",
    "iter_messages",
    "summarize",
]

_RECORDER_METADATA: Final = "assistio.recorder"
_MAGIC_SIZE: Final = 8
#: Larger than any record the recorder writes; a bigger length is damage, not data.
_RECORD_SIZE_LIMIT: Final = 1 << 30
#: What a damaged record raises: a bad length, CRC, zstd stream (the recorder's
#: compression) or string.
_DAMAGE: Final = (McapError, CRCValidationError, ZstdError, ValueError)


class LogError(AssistioError):
    """A log file is missing, unreadable, or not MCAP."""


@dataclass
class ChannelSummary:
    """One topic of a log: what it carries and how often."""

    topic: str
    schema_name: str
    count: int
    first_ns: int | None
    last_ns: int | None
    rate_hz: float  # (count - 1) / span: the mean rate between first and last message


@dataclass
class LogSummary:
    """What ``assistio inspect`` shows: channels, time span and whether the log is whole."""

    path: str
    channels: list[ChannelSummary]
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    complete: bool  # False when the footer is missing: the writer did not close the file
    metadata: dict[str, str] = field(default_factory=dict)
    profile: str = ""
    dropped: int | None = None  # messages the recorder could not keep up with; None if unknown
    damage: str = ""  # what stopped the reading, when it was damage rather than a cut


class _Scan:
    """One sequential pass over a log that stops cleanly at a truncated or damaged tail."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.complete = False
        self.damage = ""  # why the reading stopped before the footer, if it was damage
        self.profile = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[Metadata] = []

    def messages(self) -> Iterator[Message]:
        """Yield the messages in file order; keep the other records for the summary."""
        with _open_log(self.path) as f:
            records = self._records(f)
            first = next(records, None)
            if not isinstance(first, Header):
                raise LogError(f"not an MCAP file (no header record): {self.path}")
            self.profile = first.profile
            for record in records:
                if isinstance(record, Message):
                    yield record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                elif isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata.append(record)
                elif isinstance(record, Footer):
                    self.complete = True  # the closing magic is checked by the reader

    def _records(self, f: BinaryIO) -> Iterator[McapRecord]:
        reader = StreamReader(
            _WholeReads(f), validate_crcs=True, record_size_limit=_RECORD_SIZE_LIMIT
        )
        try:
            yield from reader.records
        except InvalidMagic:
            if f.tell() > _MAGIC_SIZE:  # the magic after the footer
                self.complete, self.damage = False, "bad magic after the footer"
                return
            raise LogError(f"not an MCAP file (bad magic): {self.path}") from None
        except EndOfFile:
            self.complete = False  # the writer did not close it: recovered up to here
        except _DAMAGE as exc:
            self.complete, self.damage = False, f"{type(exc).__name__}: {exc}"

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""


class _WholeReads:
    """A file whose reads return every byte asked for, or none.

    ``StreamReader`` parses a record from however many bytes a read returns; a record
    cut off by a crash must end the stream (``EndOfFile``) instead.
    """

    def __init__(self, f: BinaryIO) -> None:
        self._f = f

    def read(self, size: int = -1) -> bytes:
        data = self._f.read(size)
        return data if size < 0 or len(data) == size else b""


def _open_log(path: str) -> BinaryIO:
    """Open a log, turning OS errors into one-line LogErrors."""
    try:
        return open(path, "rb")  # the caller closes it in a with-block
    except FileNotFoundError as exc:
        raise LogError(f"no such log file: {path}") from exc
    except OSError as exc:
        raise LogError(f"cannot open log {path}: {exc.strerror}") from exc


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` in file order, tolerating a truncated tail.

    NaN/inf values were recorded as ``None``. Only JSON channels can be decoded.
    """
    wanted = None if topics is None else set(topics)
    scan = _Scan(path)
    for message in scan.messages():
        channel = scan.channels.get(message.channel_id)
        if channel is None:
            raise LogError(f"{scan.path}: message on undeclared channel {message.channel_id}")
        if wanted is not None and channel.topic not in wanted:
            continue
        if channel.message_encoding != "json":
            raise LogError(
                f"{scan.path}: topic {channel.topic!r} is {channel.message_encoding!r}, "
                "assistio.logs decodes JSON only"
            )
        yield channel.topic, message.log_time, json.loads(message.data)


def summarize(path: str | os.PathLike[str]) -> LogSummary:
    """Count messages per channel from one pass, without decoding them."""
    scan = _Scan(path)
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    for message in scan.messages():
        channel_id, log_time = message.channel_id, message.log_time
        n = counts.get(channel_id, 0)
        if n == 0:
            first[channel_id] = log_time
        counts[channel_id] = n + 1
        last[channel_id] = log_time
    channels: list[ChannelSummary] = []
    for channel_id, channel in scan.channels.items():
        count = counts.get(channel_id, 0)
        t0, t1 = first.get(channel_id), last.get(channel_id)
        span = (t1 - t0) / 1e9 if t0 is not None and t1 is not None else 0.0
        rate = (count - 1) / span if count > 1 and span > 0 else 0.0
        name = scan.schema_name(channel)
        channels.append(ChannelSummary(channel.topic, name, count, t0, t1, rate))
    start = min(first.values()) if first else None
    end = max(last.values()) if last else None
    metadata: dict[str, str] = {}
    dropped: int | None = None
    for record in scan.metadata:
        if record.name == _RECORDER_METADATA:
            dropped = int(record.metadata.get("dropped", "0"))
        else:
            metadata.update(record.metadata)
    return LogSummary(
        path=scan.path,
        channels=channels,
        start_ns=start,
        end_ns=end,
        duration_s=(end - start) / 1e9 if start is not None and end is not None else 0.0,
        complete=scan.complete,
        metadata=metadata,
        profile=scan.profile,
        dropped=dropped,
        damage=scan.damage,
    )


def format_summary(summary: LogSummary) -> str:
    """Render a summary as the text ``assistio inspect LOG`` prints."""
    if summary.complete:
        status = "complete"
    elif summary.damage:
        status = f"damaged (recovered up to the damage: {summary.damage})"
    else:
        status = "truncated (recovered up to last flush)"
    lines = [
        f"log:      {summary.path}",
        f"status:   {status}",
        f"duration: {summary.duration_s:.3f} s",
    ]
    if summary.profile:
        lines.append(f"profile:  {summary.profile}")
    if summary.dropped:
        lines.append(f"dropped:  {summary.dropped} messages (recorder fell behind)")
    for key, value in sorted(summary.metadata.items()):
        lines.append(f"meta:     {key} = {value}")
    rows = [("topic", "schema", "messages", "rate")]
    rows += [
        (c.topic, c.schema_name or "-", str(c.count), f"{c.rate_hz:.1f} Hz")
        for c in summary.channels
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines.append("channels:")
    for topic, schema, count, rate in rows:
        lines.append(
            f"  {topic:<{widths[0]}}  {schema:<{widths[1]}}  "
            f"{count:>{widths[2]}}  {rate:>{widths[3]}}"
        )
    return "\n".join(lines)
