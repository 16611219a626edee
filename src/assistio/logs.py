"""Read and summarise assistio MCAP logs, including logs cut short by a crash.

Why not just ``mcap.reader.make_reader``: on a file without footer (the process was
killed, the machine lost power) mcap 1.6's ``SeekingReader`` looks for the summary at
the end of the file, finds a partial record instead and raises (``McapError`` or
``EndOfFile``) before yielding a single message. This module streams records from the
start instead, checks each record's length against the bytes actually present, verifies
chunk CRCs, and stops cleanly at the first incomplete record. Everything up to the
recorder's last flush (at most ``flush_interval`` before the crash) is recovered and the
summary says ``complete=False``.

Reading a crashed log with the plain ``mcap`` package (no assistio) also works with its
``StreamReader``, which yields records in file order and raises at the truncated tail::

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

The ``validate_crcs=True`` matters: without it a chunk cut mid-record may be parsed
from short data. A complete log (footer present) reads normally with ``make_reader``.

A missing file, or one that is not MCAP, raises :class:`LogError` (an ``AssistioError``)
with a one-line message.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any, BinaryIO, Final

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Metadata, Schema

from assistio.errors import AssistioError

__all__ = [
    "ChannelSummary",
    "LogError",
    "LogSummary",
    "format_summary",
    "iter_messages",
    "summarize",
]

_MAGIC: Final = b"\x89MCAP0\r\n"
_RECORD_HEAD: Final = struct.Struct("<BQ")
_MESSAGE_HEAD: Final = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORDER_METADATA: Final = "assistio.recorder"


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


class _Scan:
    """One sequential pass over a log that tolerates a truncated tail."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.complete = False
        self.profile = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[Metadata] = []

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """Yield ``(channel_id, log_time_ns, data)`` in file order; stop at a damaged tail."""
        with _open_log(self.path) as f:
            for opcode, body in _records(f):
                if opcode == Opcode.MESSAGE:
                    yield _message(body)
                elif opcode == Opcode.CHUNK:
                    inner = _chunk_data(body)
                    if inner is None:
                        return  # last chunk cut short or corrupt: recovered up to here
                    yield from self._inner(inner)
                elif opcode == Opcode.FOOTER:
                    self.complete = f.read(len(_MAGIC)) == _MAGIC
                    return
                else:
                    self._other(opcode, body)

    def _inner(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        pos, end = 0, len(data)
        while pos + _RECORD_HEAD.size <= end:
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            start = pos + _RECORD_HEAD.size
            pos = start + length
            if pos > end:
                return
            if opcode == Opcode.MESSAGE:
                channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, start)
                yield channel_id, log_time, data[start + _MESSAGE_HEAD.size : pos]
            else:
                self._other(opcode, data[start:pos])

    def _other(self, opcode: int, body: bytes) -> None:
        stream = ReadDataStream(BytesIO(body))
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(stream)
            self.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(stream)
            self.channels[channel.id] = channel
        elif opcode == Opcode.METADATA:
            self.metadata.append(Metadata.read(stream))
        elif opcode == Opcode.HEADER:
            self.profile = Header.read(stream).profile

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""


def _open_log(path: str) -> BinaryIO:
    """Open a log and check its magic, turning OS errors into one-line LogErrors."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - returned to a with-block
    except FileNotFoundError as exc:
        raise LogError(f"no such log file: {path}") from exc
    except OSError as exc:
        raise LogError(f"cannot open log {path}: {exc.strerror}") from exc
    if f.read(len(_MAGIC)) != _MAGIC:
        f.close()
        raise LogError(f"not an MCAP file (bad magic): {path}")
    return f


def _records(f: BinaryIO) -> Iterator[tuple[int, bytes]]:
    """Yield whole top-level records; a record longer than the bytes left ends the scan."""
    while True:
        head = f.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            return
        opcode, length = _RECORD_HEAD.unpack(head)
        body = f.read(length)
        if len(body) < length:
            return
        yield opcode, body


def _message(body: bytes) -> tuple[int, int, bytes]:
    channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(body)
    return channel_id, log_time, body[_MESSAGE_HEAD.size :]


def _chunk_data(body: bytes) -> bytes | None:
    """Decompress a chunk and check its CRC; ``None`` if it is damaged."""
    try:
        chunk = Chunk.read(ReadDataStream(BytesIO(body)))
        if chunk.compression == "zstd":
            import zstandard

            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            return None
    except Exception:  # any damage in the last chunk means "recovered up to here"
        return None
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        return None
    return data


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` in file order, tolerating a truncated tail.

    NaN/inf values were recorded as ``None``. Only JSON channels can be decoded.
    """
    wanted = None if topics is None else set(topics)
    scan = _Scan(path)
    for channel_id, log_time, data in scan.messages():
        channel = scan.channels.get(channel_id)
        if channel is None:
            raise LogError(f"{scan.path}: message on undeclared channel {channel_id}")
        if wanted is not None and channel.topic not in wanted:
            continue
        if channel.message_encoding != "json":
            raise LogError(
                f"{scan.path}: topic {channel.topic!r} is {channel.message_encoding!r}, "
                "assistio.logs decodes JSON only"
            )
        yield channel.topic, log_time, json.loads(data)


def summarize(path: str | os.PathLike[str]) -> LogSummary:
    """Count messages per channel from one pass, without decoding them."""
    scan = _Scan(path)
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    for channel_id, log_time, _ in scan.messages():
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
    )


def format_summary(summary: LogSummary) -> str:
    """Render a summary as the text ``assistio inspect LOG`` prints."""
    status = "complete" if summary.complete else "truncated (recovered up to last flush)"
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
