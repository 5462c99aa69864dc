"""The MCAP record scanner of :mod:`gcs.logread`: top-level records one by one, a chunk's records
from its bytes, and the next valid chunk after damage.

``mcap``'s own readers want a whole file (a summary, or every record intact); these functions
read a file a writer was killed while writing, or one damaged in the middle, as far as its bytes
allow. Every function raises (or reports) rather than guesses: the caller decides whether to
resume at :func:`next_chunk` or to stop there.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterator
from io import BytesIO
from typing import Any, BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk, read_magic

MAGIC = b"\x89MCAP0\r\n"

_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


class CorruptChunkError(ValueError):
    """A chunk whose bytes were damaged (its CRC, its compression or its records)."""


class _Skipped:
    """A record read past unparsed (yielded so the scan knows the file is whole up to it)."""


_SKIPPED = _Skipped()


#: The record classes a linear scan parses (message indexes are read past: 16 bytes per
#: message that a scan does not use; unknown records are skipped, as the spec says).
_READERS: dict[int, Callable[[ReadDataStream], Any]] = {
    Opcode.HEADER: Header.read,
    Opcode.FOOTER: Footer.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK: Chunk.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read,
    Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read,
}


def read_records(f: BinaryIO, size_limit: int, skip_magic: bool = False) -> Iterator[Any]:
    """The top-level records of an MCAP file from its current offset, up to the footer, parsed
    by mcap's record classes (a top-level message, which our writer never makes, is skipped; a
    message index yields a placeholder). ``size_limit``: the longest record believed, bytes;
    ``skip_magic``: start at a record rather than at the file's magic.

    Raises:
        Exception: whatever a cut or damaged record raises (the caller resumes or truncates).
    """
    stream = ReadDataStream(f)
    if not skip_magic:
        read_magic(stream)
    while True:
        opcode, length = stream.read1(), stream.read8()
        if length > size_limit:
            raise ValueError(f"a record of {length} bytes, longer than the file")
        read = _READERS.get(opcode)
        if read is None:
            if len(stream.read(length)) != length:
                raise EOFError("the file ends inside a record")
            if opcode == Opcode.MESSAGE_INDEX:
                yield _SKIPPED
            continue
        start = stream.count
        record = read(stream)
        padding = length - (stream.count - start)
        if padding < 0:
            raise ValueError("a record longer than its length says")
        if padding and len(stream.read(padding)) != padding:
            raise EOFError("the file ends inside a record")
        yield record
        if isinstance(record, Footer):
            read_magic(stream)
            return


def chunk_records(chunk: Chunk, as_messages: bool) -> list:
    """The records of a chunk: schemas and channels as mcap records, messages as
    :class:`mcap.records.Message` (``as_messages``) or ``(channel_id, log_time, data)`` tuples
    (the fast path: a struct over the decompressed chunk, no stream object per field)."""
    if chunk.compression == "zstd":
        try:
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            raise CorruptChunkError(f"the chunk does not decompress ({exc})") from None
    elif chunk.compression == "":
        data = chunk.data
    else:  # lz4 and anything else: mcap's own way
        try:
            return [
                (r.channel_id, r.log_time, r.data) if isinstance(r, Message) and not as_messages else r
                for r in breakup_chunk(chunk, validate_crc=True)
            ]
        except Exception as exc:
            raise CorruptChunkError(f"the chunk does not decode ({type(exc).__name__})") from None
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CorruptChunkError("CRC mismatch in a chunk")
    out: list[Any] = []
    append = out.append
    off, end = 0, len(data)
    head, msg = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while off < end:
        op, length = head(data, off)
        body = off + 9
        nxt = body + length
        if nxt > end:
            raise CorruptChunkError("a record runs past the end of its chunk")
        if op == Opcode.MESSAGE:
            cid, seq, log_time, pub_time = msg(data, body)
            if as_messages:
                append(
                    Message(
                        channel_id=cid,
                        log_time=log_time,
                        data=data[body + 22 : nxt],
                        publish_time=pub_time,
                        sequence=seq,
                    )
                )
            else:
                append((cid, log_time, data[body + 22 : nxt]))
        elif op == Opcode.SCHEMA:
            append(Schema.read(ReadDataStream(BytesIO(data[body:nxt]))))
        elif op == Opcode.CHANNEL:
            append(Channel.read(ReadDataStream(BytesIO(data[body:nxt]))))
        off = nxt
    return out


_RECORD_NAMES = {
    Opcode.CHUNK: "chunk",
    Opcode.MESSAGE_INDEX: "message index",
    Opcode.METADATA: "metadata record",
    Opcode.ATTACHMENT: "attachment",
    Opcode.DATA_END: "data end record",
    Opcode.FOOTER: "footer",
}


def error_reason(exc: Exception) -> str:
    """An exception as one line: its type, and its message if it has one."""
    return type(exc).__name__ + (f": {exc}" if str(exc) else "")


_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, name length
_COMPRESSIONS = (b"", b"zstd", b"lz4")
_SEARCH_BLOCK = 1 << 20


def next_chunk(f: Any, start: int, size: int) -> int | None:
    """The offset of the first whole, valid chunk record at or after byte ``start`` of a file of
    ``size`` bytes (its layout, its compression and its CRC check out), or None."""
    pos = start
    while pos < size:
        f.seek(pos)
        block = f.read(_SEARCH_BLOCK + _CHUNK_HEAD.size)
        if not block:
            return None
        at = block.find(bytes([Opcode.CHUNK]))
        while 0 <= at < _SEARCH_BLOCK:
            if _valid_chunk_at(f, pos + at, size):
                return pos + at
            at = block.find(bytes([Opcode.CHUNK]), at + 1)
        pos += _SEARCH_BLOCK
    return None


def _valid_chunk_at(f: Any, off: int, size: int) -> bool:
    f.seek(off)
    head = f.read(_CHUNK_HEAD.size)
    if len(head) < _CHUNK_HEAD.size:
        return False
    _, length, t0, t1, raw_size, crc, name_len = _CHUNK_HEAD.unpack(head)
    if off + 9 + length > size or name_len > 8 or length < 40 + name_len or t1 < t0:
        return False
    name = f.read(name_len)
    if name not in _COMPRESSIONS or raw_size > 1 << 32:
        return False
    (records_len,) = struct.unpack("<Q", f.read(8))
    if records_len != length - 40 - name_len:
        return False
    data = f.read(records_len)
    chunk = Chunk(
        compression=name.decode(), data=data, message_start_time=t0, message_end_time=t1,
        uncompressed_size=raw_size, uncompressed_crc=crc,
    )  # fmt: skip
    try:
        chunk_records(chunk, as_messages=False)
    except Exception:
        return False
    return True


def record_kind_at(f: Any, offset: int) -> str:
    """What kind of record starts at byte ``offset``, e.g. ``"chunk"`` (for the warning)."""
    try:
        f.seek(offset)
        op = f.read(1)
    except OSError:
        return "record"
    return _RECORD_NAMES.get(op[0], "record") if op else "record"
