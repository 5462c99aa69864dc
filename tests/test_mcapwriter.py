"""The crash-safe chunk writer on real MCAP files, read back by mcap's own readers."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader

from gcs.mcapwriter import ChunkedWriter


def _schema(name: str) -> bytes:
    return json.dumps({"title": name, "type": "object"}).encode()


def _writer(path: Path, **kw) -> ChunkedWriter:
    args = {
        "chunk_size": 1024,
        "library": "test",
        "schema_data": _schema,
        "schema_encoding": "jsonschema",
        "message_encoding": "json",
    }
    return ChunkedWriter(path, **{**args, **kw})


def _payload(k: int) -> bytes:
    return json.dumps({"k": k, "pad": "x" * 100}).encode()


def _records_until_cut(path: Path, emit_chunks: bool = False) -> list:
    """The records of a file that may end without its summary, as far as they are whole."""
    out = []
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, emit_chunks=emit_chunks).records:
                out.append(r)
        except EndOfFile:
            pass
    return out


def test_messages_come_back_in_chunks_with_their_channels_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    w = _writer(path)
    w.add_metadata("covernet.test", {"a": "1"})
    w.start_timer(0)
    w.register_schema("custom.A", b'{"title": "custom"}')
    for k in range(60):
        topic = "/a" if k % 2 else "/b"
        w.write(topic, "custom.A" if topic == "/a" else "plain.B", k * 1000, _payload(k), {"m": topic})
    w.write("/b", "plain.B", -5, _payload(99))  # before the log's start: clamped to 0
    assert w.has_channel("/a") and w.has_schema("plain.B") and not w.has_channel("/c")
    w.close()
    st = w.stats()
    assert st["messages"] == 61 and st["channels"] == 2 and st["dropped"] == 0 and st["closed"]
    assert st["bytes"] == path.stat().st_size

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [(c.topic, s.name, m.log_time, json.loads(m.data)["k"]) for s, c, m in reader.iter_messages()]
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
    assert summary.statistics.chunk_count > 3  # 1 KiB chunks: the messages span several
    assert {s.name: s.data for s in summary.schemas.values()} == {
        "custom.A": b'{"title": "custom"}',
        "plain.B": _schema("plain.B"),
    }
    assert {c.topic: dict(c.metadata) for c in summary.channels.values()} == {
        "/a": {"m": "/a"},
        "/b": {"m": "/b"},
    }
    assert all(c.message_encoding == "json" for c in summary.channels.values())
    assert meta == {"covernet.test": {"a": "1"}}
    expected = [("/a" if k % 2 else "/b", "custom.A" if k % 2 else "plain.B", k * 1000, k) for k in range(60)]
    assert sorted(got) == sorted([*expected, ("/b", "plain.B", 0, 99)])


def test_a_flushed_file_is_readable_before_it_is_closed(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    w = _writer(path, chunk_size=1 << 20)  # one chunk would hold everything
    w.start_timer(0)
    for k in range(5):
        w.write("/a", "plain.A", k, _payload(k))
    assert not [r for r in _records_until_cut(path) if isinstance(r, Message)]  # still in the open chunk
    w.flush()
    msgs = [r for r in _records_until_cut(path) if isinstance(r, Message)]
    assert [json.loads(m.data)["k"] for m in msgs] == list(range(5))
    w.close()


def test_the_timer_ends_the_chunk_while_writing(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    w = _writer(path, chunk_size=1 << 20)
    w.start_timer(0.05)
    w.write("/a", "plain.A", 1, _payload(1))
    deadline = time.monotonic() + 10.0
    while w.stats()["timer_flushes"] == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert w.stats()["timer_flushes"] >= 1
    chunks = [r for r in _records_until_cut(path, emit_chunks=True) if isinstance(r, Chunk)]
    assert len(chunks) == 1
    w.close()
    w.close()  # idempotent


def test_errors_are_counted_and_logged_once_never_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    def no_schema(name: str) -> bytes:
        raise KeyError(name)

    logger = logging.getLogger("test.mcapwriter")
    w = _writer(tmp_path / "w.mcap", schema_data=no_schema, logger=logger)
    w.start_timer(0)
    with caplog.at_level("ERROR", logger="test.mcapwriter"):
        w.write("/a", "missing.A", 0, b"{}")
        w.write("/b", "missing.B", 0, b"{}")
    w.close()
    w.write("/c", "missing.C", 0, b"{}")  # after close: dropped, silently
    st = w.stats()
    assert st["messages"] == 0 and st["dropped"] == 3
    assert [r.name for r in caplog.records] == ["test.mcapwriter"]
    assert "flight log write failed on /a" in caplog.records[0].getMessage()
