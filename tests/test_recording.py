"""Recorder and log reader: round trip, rates, flushing, crash recovery, errors."""

from __future__ import annotations

import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from assistio.errors import AssistioError
from assistio.logs import LogError, format_summary, iter_messages, summarize
from assistio.recording import Recorder, RecordingError, encode_message

FRAME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"t": {"type": "number"}, "q": {"type": "array", "items": {"type": "number"}}},
}
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _frame(i: int) -> dict[str, Any]:
    return {"t": i * 1e-3, "seq": i, "q": np.arange(7.0) + i, "nested": {"ok": i % 2 == 0}}


def test_round_trip_values(tmp_path: Path) -> None:
    path = tmp_path / "rt.mcap"
    messages = [
        {"int": 3, "float": 0.25, "str": "x", "bool": True, "none": None},
        {"nested": {"a": [1, 2, {"b": -1.5}]}, "tuple": (1, 2)},
        {"arr": np.array([[1.0, 2.0], [3.0, 4.5]]), "i64": np.int64(7), "f32": np.float32(0.5)},
        {"nan": float("nan"), "inf": np.inf, "arr": np.array([1.0, np.nan, -np.inf])},
        {"b": np.bool_(True), "deep": {"x": [np.float64("nan")]}},
    ]
    with Recorder(path, metadata={"operator": "sim-7"}) as rec:
        rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
        for i, m in enumerate(messages):
            rec.write("/frame", 1_000 + i, m)
    got = list(iter_messages(path))
    assert [(t, ts) for t, ts, _ in got] == [("/frame", 1_000 + i) for i in range(5)]
    decoded = [m for _, _, m in got]
    assert decoded[0] == {"int": 3, "float": 0.25, "str": "x", "bool": True, "none": None}
    assert decoded[1] == {"nested": {"a": [1, 2, {"b": -1.5}]}, "tuple": [1, 2]}
    assert decoded[2] == {"arr": [[1.0, 2.0], [3.0, 4.5]], "i64": 7, "f32": 0.5}
    assert decoded[3] == {"nan": None, "inf": None, "arr": [1.0, None, None]}  # NaN -> null
    assert decoded[4] == {"b": True, "deep": {"x": [None]}}
    summary = summarize(path)
    assert summary.complete
    assert summary.metadata == {"operator": "sim-7"}
    assert summary.dropped == 0
    assert summary.profile == "assistio"


def test_encode_message_is_strict_json() -> None:
    raw = encode_message({"x": float("nan"), "y": [np.float32("inf")]})
    assert json.loads(raw, parse_constant=lambda c: pytest.fail(f"invalid JSON {c}")) == {
        "x": None,
        "y": [None],
    }


def test_plain_mcap_package_reads_a_log(tmp_path: Path) -> None:
    """A log must be readable with mcap + json alone, no assistio decoder."""
    path = tmp_path / "plain.mcap"
    with Recorder(path) as rec:
        rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
        rec.add_channel("/status", "assistio.Status", {"type": "object"})
        for i in range(50):
            rec.write("/frame", i * 1_000_000, _frame(i))
        rec.write("/status", 49 * 1_000_000, {"state": "ACTIVE"})
    with open(path, "rb") as f:
        reader = make_reader(f)
        rows = list(reader.iter_messages())
    assert len(rows) == 51
    schema, channel, message = rows[0]
    assert schema is not None and schema.encoding == "jsonschema"
    assert json.loads(schema.data) == FRAME_SCHEMA
    assert channel.message_encoding == "json"
    assert json.loads(message.data)["q"] == list(np.arange(7.0))
    topics = [c.topic for _, c, _ in rows]
    assert topics.count("/frame") == 50 and topics.count("/status") == 1


def test_summarize_counts_and_rates(tmp_path: Path) -> None:
    path = tmp_path / "rate.mcap"
    t0 = 5_000_000_000
    with Recorder(path) as rec:
        rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
        rec.add_channel("/slow", "assistio.Slow", {"type": "object"})
        for i in range(2000):  # 1 kHz for 2 s
            t = t0 + i * 1_000_000
            rec.write("/frame", t, _frame(i))
            if i % 100 == 0:  # 10 Hz
                rec.write("/slow", t, {"i": i})
    s = summarize(path)
    assert s.complete
    assert s.start_ns == t0
    assert s.end_ns == t0 + 1999 * 1_000_000
    assert s.duration_s == pytest.approx(1.999)
    by_topic = {c.topic: c for c in s.channels}
    frame, slow = by_topic["/frame"], by_topic["/slow"]
    assert (frame.count, frame.schema_name) == (2000, "assistio.Frame")
    assert frame.rate_hz == pytest.approx(1000.0)
    assert (frame.first_ns, frame.last_ns) == (t0, t0 + 1999 * 1_000_000)
    assert slow.count == 20
    assert slow.rate_hz == pytest.approx(10.0)
    slow_rows = iter_messages(path, topics=["/slow"])
    assert [m["i"] for _, _, m in slow_rows] == list(range(0, 2000, 100))
    text = format_summary(s)
    assert "complete" in text and "truncated" not in text
    assert "/frame" in text and "assistio.Frame" in text and "2000" in text
    assert "1000.0 Hz" in text and "10.0 Hz" in text and "1.999 s" in text


def _read_while_recording(path: Path, flush_interval: float) -> tuple[int, int]:
    """Write at about 1 kHz for 1.2 s, then read the open log: (written, readable)."""
    rec = Recorder(path, flush_interval=flush_interval)
    try:
        rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
        sizes = []
        start = time.monotonic()
        i = 0
        while time.monotonic() - start < 1.2:
            rec.write("/frame", i * 1_000_000, _frame(i))
            i += 1
            if i % 100 == 0:
                sizes.append(path.stat().st_size)
            time.sleep(0.001)
        # The file grew while writing continued, well before close().
        assert sizes[-1] > sizes[0]
        summary = summarize(path)
        assert not summary.complete
        recovered = summary.channels[0].count
        times = [t for _, t, _ in iter_messages(path)]
        assert times == [k * 1_000_000 for k in range(len(times))]
        assert "truncated (recovered up to last flush)" in format_summary(summary)
    finally:
        rec.close()
    assert summarize(path).complete
    assert summarize(path).channels[0].count == i
    return i, recovered


def test_flush_interval_makes_data_readable_before_close(tmp_path: Path) -> None:
    written, recovered = _read_while_recording(tmp_path / "live.mcap", flush_interval=0.2)
    assert 0 < recovered <= written


@pytest.mark.realtime
def test_at_most_one_flush_interval_is_not_yet_on_disk(tmp_path: Path) -> None:
    written, recovered = _read_while_recording(tmp_path / "live.mcap", flush_interval=0.2)
    # Everything older than one flush interval (+ slack) is on disk.
    assert recovered >= written - 0.6 * 1000


CRASH_WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from assistio.recording import Recorder

    rec = Recorder(sys.argv[1])  # default flush_interval=1.0
    rec.add_channel("/frame", "assistio.Frame", {"type": "object"})
    print("ready", flush=True)
    period = 0.001
    start = time.monotonic()
    i = 0
    while True:
        rec.write("/frame", i * 1_000_000, {"i": i, "q": np.full(20, i * 0.5)})
        i += 1
        delay = start + i * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    """
)


def _killed_recording(path: Path) -> list[tuple[str, int, dict[str, Any]]]:
    """Record at 1 kHz in a child process, SIGKILL it after 2.5 s; what the log holds."""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [sys.executable, "-c", CRASH_WRITER, str(path)], stdout=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(2.5)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    summary = summarize(path)
    assert not summary.complete
    assert summary.dropped is None  # the recorder never got to write its own stats
    rows = list(iter_messages(path))
    assert rows, "nothing recovered"
    assert [m["i"] for _, _, m in rows] == list(range(len(rows)))  # no gaps, in order
    times = [t for _, t, _ in rows]
    assert all(b > a for a, b in itertools.pairwise(times))
    assert summary.channels[0].count == len(rows)
    assert rows[-1][2]["q"] == [rows[-1][2]["i"] * 0.5] * 20

    # What the plain mcap package does with the same file: the seeking reader needs the
    # footer and fails; its StreamReader yields everything up to the cut, then raises.
    with open(path, "rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())
    plain = []
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    plain.append((channels[record.channel_id], json.loads(record.data)["i"]))
        except Exception:
            pass
    assert plain == [("/frame", k) for k in range(len(rows))]
    return rows


@pytest.mark.slow
def test_sigkill_mid_recording_recovers_up_to_last_flush(tmp_path: Path) -> None:
    _killed_recording(tmp_path / "crash.mcap")


@pytest.mark.realtime
def test_sigkill_after_2_5_s_loses_at_most_one_flush_interval(tmp_path: Path) -> None:
    rows = _killed_recording(tmp_path / "crash.mcap")
    assert len(rows) >= 1500  # 2.5 s at 1 kHz, flushed every second


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mcap"
    for call in (summarize, lambda p: list(iter_messages(p))):
        with pytest.raises(LogError, match="no such log file") as info:
            call(missing)
        assert isinstance(info.value, AssistioError)
        assert "\n" not in str(info.value)


def test_non_mcap_file_is_a_clear_error(tmp_path: Path) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("this is not a log\n" * 10)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for path in (bogus, empty):
        with pytest.raises(LogError, match="not an MCAP file") as info:
            summarize(path)
        assert "\n" not in str(info.value)


def _chunked_log(path: Path, chunks: int = 5, per_chunk: int = 10) -> list[int]:
    """A complete log of `chunks` flushed chunks; returns the file size after each flush."""
    ends = []
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="assistio", library="test")
        schema = writer.register_schema("assistio.Frame", "jsonschema", b"{}")
        channel = writer.register_channel("/frame", "json", schema)
        for i in range(chunks * per_chunk):
            writer.add_message(channel, i * 1_000_000, json.dumps({"i": i}).encode(), 0)
            if (i + 1) % per_chunk == 0:
                writer.flush()
                ends.append(f.tell())
        writer.finish()
    return ends


def _inside_chunk_at(data: bytes, offset: int) -> int:
    """The middle of the chunk record that starts at `offset`."""
    opcode, length = struct.unpack_from("<BQ", data, offset)
    assert opcode == 0x06  # a chunk
    return offset + 9 + length // 2


def test_a_log_cut_mid_record_is_read_up_to_the_last_whole_chunk(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    ends = _chunked_log(whole)
    data = whole.read_bytes()
    assert [m["i"] for _, _, m in iter_messages(whole)] == list(range(50))
    cuts = [_inside_chunk_at(data, end) for end in ends[:-1]]  # inside chunk k + 1
    cuts.append(len(data) - 3)  # inside the closing magic
    for k, cut in enumerate(cuts, start=1):
        path = tmp_path / f"cut{k}.mcap"
        path.write_bytes(data[:cut])
        expected = list(range(50)) if cut > ends[-1] else list(range(10 * k))
        assert [m["i"] for _, _, m in iter_messages(path)] == expected, cut
        summary = summarize(path)
        assert not summary.complete and summary.damage == ""
        assert summary.channels[0].count == len(expected)
        assert "truncated (recovered up to last flush)" in format_summary(summary)


def test_a_damaged_chunk_ends_the_reading_and_says_so(tmp_path: Path) -> None:
    path = tmp_path / "damaged.mcap"
    ends = _chunked_log(path)
    data = bytearray(path.read_bytes())
    middle = _inside_chunk_at(data, ends[1])  # inside the third chunk's compressed data
    data[middle : middle + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    assert [m["i"] for _, _, m in iter_messages(path)] == list(range(20))
    summary = summarize(path)
    assert not summary.complete and summary.channels[0].count == 20
    assert summary.damage  # a CRC or zstd error, named
    line = next(x for x in format_summary(summary).splitlines() if x.startswith("status:"))
    assert line.startswith("status:   damaged (recovered up to the damage: ")


def test_garbage_is_a_one_line_error_also_after_the_magic(tmp_path: Path) -> None:
    noise = np.random.default_rng(0).bytes(4096)
    for name, content in [("noise", noise), ("magic-then-noise", b"\x89MCAP0\r\n" + noise)]:
        path = tmp_path / f"{name}.mcap"
        path.write_bytes(content)
        with pytest.raises(LogError, match="not an MCAP file") as info:
            summarize(path)
        assert "\n" not in str(info.value) and str(path) in str(info.value)
        with pytest.raises(LogError, match="not an MCAP file"):
            list(iter_messages(path))


class _Unencodable:
    pass


def test_writer_thread_error_surfaces_on_next_write(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "bad.mcap")
    rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
    rec.write("/frame", 1, {"obj": _Unencodable()})
    deadline = time.monotonic() + 2.0
    with pytest.raises(RecordingError, match="_Unencodable") as info:
        while time.monotonic() < deadline:
            rec.write("/frame", 2, {"ok": 1})
            time.sleep(0.01)
    assert isinstance(info.value.__cause__, TypeError)
    with pytest.raises(RecordingError, match="earlier error"):
        rec.write("/frame", 3, {"ok": 1})
    rec.close()  # already reported: close does not raise it twice
    rec.close()


def test_writer_thread_error_surfaces_on_close(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "bad2.mcap")
    rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
    rec.write("/frame", 1, {"obj": _Unencodable()})
    with pytest.raises(RecordingError, match=r"not JSON|cannot record"):
        rec.close()
    rec.close()  # idempotent afterwards


def test_full_queue_counts_drops_instead_of_blocking(tmp_path: Path) -> None:
    path = tmp_path / "drops.mcap"
    with Recorder(path, queue_size=10) as rec:
        rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
        for i in range(5000):
            rec.write("/frame", i, _frame(i))  # a blocking write would drop nothing
        dropped = rec.dropped
    assert dropped > 0
    s = summarize(path)
    assert s.dropped == rec.dropped
    assert s.channels[0].count == 5000 - rec.dropped


def test_usage_errors(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "use.mcap")
    with pytest.raises(RecordingError, match="add_channel"):
        rec.write("/nope", 1, {})
    rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)
    rec.add_channel("/frame", "assistio.Frame", FRAME_SCHEMA)  # identical: fine
    with pytest.raises(RecordingError, match="already added"):
        rec.add_channel("/frame", "assistio.Other", FRAME_SCHEMA)
    rec.close()
    with pytest.raises(RecordingError, match="closed"):
        rec.write("/frame", 1, {})
    with pytest.raises(RecordingError, match="cannot create log"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap")
