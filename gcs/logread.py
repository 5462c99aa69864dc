"""Reading flight logs in one streaming pass, complete or cut short, and repairing them.

:class:`LogScan` walks an MCAP file record by record (chunk by chunk, never the whole file in
memory) and yields its messages in file order. A file whose writer was killed has no summary
and ends inside a chunk: ``mcap``'s seeking reader rejects it, so the scan reads every complete
chunk, stops at the first record it cannot read, and reports what was cut in
:attr:`LogScan.truncation` (its :meth:`Truncation.warning` is the line the review commands
print). Progress by bytes read goes to stderr for files larger than :data:`PROGRESS_MIN_BYTES`.
:func:`repair` rewrites what a scan recovers as a complete, indexed file. The record-level
reading (records, chunks, resuming after damage) is :mod:`gcs.mcapscan`'s.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.writer import CompressionType, Writer

# the `X as X` imports are re-exports: callers import these names from gcs.logread
from gcs.mcapscan import MAGIC as MAGIC
from gcs.mcapscan import CorruptChunkError as CorruptChunkError
from gcs.mcapscan import chunk_records, error_reason, next_chunk, read_records, record_kind_at
from gcs.progress import Progress

#: Files at least this large show progress on stderr.
PROGRESS_MIN_BYTES = 8 * 1024 * 1024


class LogError(ValueError):
    """A file that is not a readable flight log (missing, not MCAP); the message is one line."""


@dataclass(frozen=True)
class Corruption:
    """Damage in the middle of a log: what could not be read there, and where reading went on.

    Attributes:
        at_byte: offset of the damaged record.
        resumed_at: offset of the next valid chunk, where the scan went on (None: none after).
        reason: what was wrong, e.g. ``CRC mismatch in a chunk``.
    """

    at_byte: int
    resumed_at: int | None
    reason: str

    def describe(self) -> str:
        if self.resumed_at is None:
            return f"corrupt at byte {self.at_byte} ({self.reason})"
        return (
            f"corrupt at byte {self.at_byte} ({self.reason}): {self.resumed_at - self.at_byte} bytes "
            f"skipped, reading went on at the next valid chunk (byte {self.resumed_at})"
        )


@dataclass(frozen=True)
class Truncation:
    """Where a log that ends without its summary was cut.

    Attributes:
        complete_bytes: bytes of the file read as complete records.
        dropped_bytes: bytes after them that could not be read (a partial chunk or record).
        last_log_time_ns: the latest log time of the messages recovered (None: none).
        data_complete: the cut fell after the data section (only the summary is damaged).
        reason: what the reader met, e.g. ``EndOfFile``.
    """

    complete_bytes: int
    dropped_bytes: int
    last_log_time_ns: int | None
    data_complete: bool
    reason: str
    cut_record: str = "chunk"

    def warning(self, path: str | Path) -> str:
        """One line for the operator."""
        upto = (
            "no message" if self.last_log_time_ns is None else f"log time {self.last_log_time_ns / 1e9:.3f} s"
        )
        if self.data_complete:
            return f"warning: {path}: the summary section is damaged ({self.reason}); every message was read"
        cut = (
            f"{self.dropped_bytes} bytes of a partial {self.cut_record} dropped"
            if self.dropped_bytes
            else "it ends on a complete chunk (what was after it never reached the disk)"
        )
        return (
            f"warning: {path}: the log ends without its summary (the writer crashed or was killed): "
            f"read up to {upto}; {cut}"
        )


class Entry(NamedTuple):
    """One message: its channel's topic and schema name, log time, JSON payload bytes."""

    topic: str
    schema: str
    log_time_ns: int
    data: bytes
    channel_id: int


@dataclass
class LogScan:
    """One pass over a log. Iterate it for its :class:`Entry` values (file order); the other
    attributes fill in as the pass goes and are final after it.

    Args:
        path: the ``.mcap`` file.
        progress: show progress on stderr for large files.

    Raises (on iteration or :meth:`check`):
        LogError: the file is missing, unreadable or not an MCAP file.
    """

    path: Path
    progress: bool = False
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    statistics: Statistics | None = None
    complete: bool = False
    truncation: Truncation | None = None
    corruptions: list[Corruption] = field(default_factory=list)
    messages: int = 0
    size_bytes: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None

    def __post_init__(self) -> None:
        self.path = Path(self.path)

    def warning(self) -> str | None:
        """The line the review commands print about a damaged or cut file (None: a whole one);
        final after the pass."""
        parts = []
        if self.corruptions:
            shown = "; ".join(c.describe() for c in self.corruptions[:3])
            more = len(self.corruptions) - 3
            parts.append(
                f"warning: {self.path}: the file is corrupt: {shown}" + (f"; {more} more" if more > 0 else "")
            )
        if self.truncation is not None:
            parts.append(self.truncation.warning(self.path))
        return " / ".join(parts) if parts else None

    def check(self) -> None:
        """Raise :class:`LogError` unless the file exists and starts like an MCAP file."""
        p = self.path
        try:
            if p.is_dir():
                raise LogError(f"{p}: is a folder, not an MCAP file")
            with open(p, "rb") as f:
                head = f.read(len(MAGIC))
        except FileNotFoundError:
            raise LogError(f"{p}: no such file") from None
        except PermissionError:
            raise LogError(f"{p}: permission denied") from None
        except OSError as exc:
            raise LogError(f"{p}: cannot read ({exc.strerror or exc})") from None
        if len(head) == 0:
            raise LogError(f"{p}: empty file, not an MCAP file")
        if head != MAGIC:
            raise LogError(f"{p}: not an MCAP file (bad magic)")

    def __iter__(self) -> Iterator[Entry]:
        channels, schemas = self.channels, self.schemas
        names: dict[int, tuple[str, str]] = {}
        for r in self._scan(as_messages=False):
            if type(r) is tuple:
                cid, log_time, data = r
            elif isinstance(r, Message):  # a message outside any chunk (an unchunked file)
                cid, log_time, data = r.channel_id, r.log_time, r.data
            else:
                continue
            name = names.get(cid)
            if name is None:
                ch = channels[cid]
                sc = schemas.get(ch.schema_id)
                name = names[cid] = (ch.topic, sc.name if sc else "")
            yield Entry(name[0], name[1], log_time, data, cid)

    def raw(self) -> Iterator[Schema | Channel | Message | Metadata | Attachment]:
        """The data section's records in file order: schemas and channels (once each), messages,
        metadata and attachments; what ``gcs log repair`` copies."""
        return self._scan(as_messages=True)

    def _scan(self, as_messages: bool) -> Iterator[Any]:
        self.check()
        self.size_bytes = os.path.getsize(self.path)
        bar = Progress(
            f"reading {self.path.name}", enabled=self.progress and self.size_bytes >= PROGRESS_MIN_BYTES
        )
        step = max(1, self.size_bytes // 100)
        next_report = step
        good = 0
        data_end = False
        with open(self.path, "rb") as f:
            records = read_records(f, max(1024, self.size_bytes))
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as exc:  # a cut file, or a damaged record header
                    resume = next_chunk(f, good + 1, self.size_bytes)
                    if resume is not None:
                        self.corruptions.append(Corruption(good, resume, error_reason(exc)))
                        f.seek(resume)
                        records = read_records(f, max(1024, self.size_bytes), skip_magic=True)
                        good = resume
                        continue
                    self.truncation = Truncation(
                        complete_bytes=good,
                        dropped_bytes=max(0, self.size_bytes - good),
                        last_log_time_ns=self.last_log_time_ns,
                        data_complete=data_end or self.complete,
                        reason=error_reason(exc),
                        cut_record=record_kind_at(f, good),
                    )
                    break
                try:
                    inner = chunk_records(record, as_messages) if isinstance(record, Chunk) else (record,)
                except CorruptChunkError as exc:  # the chunk is skipped; the next record is whole
                    self.corruptions.append(Corruption(good, f.tell(), str(exc)))
                    good = f.tell()
                    continue
                for r in inner:
                    if type(r) is tuple:
                        if self._count(r[0], r[1]):
                            yield r
                    elif self._take(r):
                        yield r
                if isinstance(record, DataEnd):
                    data_end = True
                elif isinstance(record, Footer):
                    self.complete = True
                good = f.tell()
                if good >= next_report:
                    bar(good / self.size_bytes)
                    next_report = good + step
        if bar.enabled:
            bar(1.0 if self.complete or not self.size_bytes else good / self.size_bytes)
            bar.done(f"{self.messages} messages")

    def _count(self, channel_id: int, t: int) -> bool:
        if channel_id not in self.channels:
            return False
        self.messages += 1
        if self.first_log_time_ns is None or t < self.first_log_time_ns:
            self.first_log_time_ns = t
        if self.last_log_time_ns is None or t > self.last_log_time_ns:
            self.last_log_time_ns = t
        return True

    def _take(self, r) -> bool:
        """Note a record; True if it belongs to the data (a new schema or channel, a message,
        metadata, an attachment)."""
        if isinstance(r, Message):
            return self._count(r.channel_id, r.log_time)
        if isinstance(r, Schema):
            if r.id in self.schemas:
                return False
            self.schemas[r.id] = r
            return True
        if isinstance(r, Channel):
            if r.id in self.channels:
                return False
            self.channels[r.id] = r
            return True
        if isinstance(r, Metadata):
            self.metadata[r.name] = dict(r.metadata)
            return True
        if isinstance(r, Attachment):
            self.attachments.append(r)
            return True
        if isinstance(r, Statistics):
            self.statistics = r
        elif isinstance(r, Header):
            self.header = r
        return False

    def entries(self) -> list[Entry]:
        """Every message (loads them all: for small logs and tests)."""
        return list(self)


# ---------------------------------------------------------------------------------- repair


def repair(src: Path, dst: Path, progress: bool = False) -> dict[str, Any]:
    """Rewrite a log (typically one cut short) as a complete, indexed MCAP file: every record
    the linear scan recovers, in order, plus a ``covernet.repair`` metadata record.

    Raises:
        LogError: ``src`` is not an MCAP file, or ``dst`` is ``src``.
    """
    if dst.resolve() == src.resolve():
        raise LogError(f"{dst}: the repaired file must not replace the log it repairs")
    scan = LogScan(src, progress=progress)
    scan.check()
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    try:
        with open(tmp, "wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            started = False
            for r in scan.raw():
                if not started:
                    _start(writer, scan)
                    started = True
                _copy(writer, r, schemas, channels)
            if not started:
                _start(writer, scan)
            t = scan.truncation
            corrupt = scan.corruptions
            writer.add_metadata(
                "covernet.repair",
                {
                    "source": str(src),
                    "source_complete": str(scan.complete).lower(),
                    "messages": str(scan.messages),
                    "dropped_bytes": str(t.dropped_bytes if t else 0),
                    "last_log_time_ns": str(
                        scan.last_log_time_ns if scan.last_log_time_ns is not None else ""
                    ),
                    "reason": t.reason if t else "",
                    "corrupt_at_bytes": ",".join(str(c.at_byte) for c in corrupt),
                },
            )
            writer.finish()
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {
        "messages": scan.messages,
        "complete": scan.complete,
        "warning": scan.warning(),
    }


def _start(writer: Writer, scan: LogScan) -> None:
    h = scan.header
    library = (
        f"{h.library} (repaired by covernet-fleet gcs log repair)" if h else "covernet-fleet gcs log repair"
    )
    writer.start(profile=h.profile if h else "", library=library)


def _copy(writer: Writer, r: Any, schemas: dict[int, int], channels: dict[int, int]) -> None:
    if isinstance(r, Message):
        cid = channels.get(r.channel_id)
        if cid is not None:
            writer.add_message(
                channel_id=cid,
                log_time=r.log_time,
                data=r.data,
                publish_time=r.publish_time,
                sequence=r.sequence,
            )
    elif isinstance(r, Schema):
        schemas[r.id] = writer.register_schema(name=r.name, encoding=r.encoding, data=r.data)
    elif isinstance(r, Channel):
        sid = schemas.get(r.schema_id, 0) if r.schema_id else 0
        channels[r.id] = writer.register_channel(
            topic=r.topic, message_encoding=r.message_encoding, schema_id=sid, metadata=dict(r.metadata)
        )
    elif isinstance(r, Metadata):
        writer.add_metadata(r.name, dict(r.metadata))
    elif isinstance(r, Attachment):
        writer.add_attachment(
            create_time=r.create_time, log_time=r.log_time, name=r.name, media_type=r.media_type, data=r.data
        )
