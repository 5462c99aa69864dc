"""A crash-safe MCAP writer: small zstd chunks, channels and schemas registered on first use, and
a timer thread that ends the open chunk and fsyncs the file.

:class:`ChunkedWriter` owns the file and mcap's :class:`mcap.writer.Writer`: what a flight log
is made of (topics, schemas, scenes) is :mod:`gcs.recorder`'s. A writer killed with SIGKILL
loses at most the open chunk and what came after the last timer flush; a write error is counted
and logged once, never raised, so a full disk does not bring down the flight.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

log = logging.getLogger(__name__)


class ChunkedWriter:
    """One MCAP file written in chunks of ``chunk_size`` bytes (before compression). Thread-safe:
    every method takes :attr:`lock`, an ``RLock`` its owner may hold across several writes to
    keep them together.

    Args:
        path: the ``.mcap`` file (its folder must exist; an existing file is replaced).
        chunk_size: bytes of messages per chunk before compression.
        library: the header's ``library`` field.
        schema_data: the schema bytes of a schema name, for a channel whose schema was not
            registered with :meth:`register_schema`.
        schema_encoding: the ``encoding`` of every schema (e.g. ``"jsonschema"``).
        message_encoding: the ``message_encoding`` of every channel (e.g. ``"json"``).
        logger: where the first error goes (the owner's, so it names the owner).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int,
        library: str,
        schema_data: Callable[[str], bytes],
        schema_encoding: str,
        message_encoding: str,
        logger: logging.Logger = log,
    ) -> None:
        self.path = Path(path)
        self.lock = threading.RLock()
        self._schema_data = schema_data
        self._schema_encoding = schema_encoding
        self._message_encoding = message_encoding
        self._log = logger
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._messages = 0
        self._dropped = 0
        self._timer_flushes = 0
        self._dirty = False
        self._closed = False
        self._error_logged = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._file = open(self.path, "wb")  # closed by close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=library)

    # ------------------------------------------------------------------------ records

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record ``name`` of string pairs."""
        with self.lock:
            self._writer.add_metadata(name, data)

    def add_attachment(
        self, *, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        """An attachment (times in integer nanoseconds)."""
        with self.lock:
            self._writer.add_attachment(
                create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
            )

    def has_channel(self, topic: str) -> bool:
        """Whether ``topic`` has its channel already."""
        return topic in self._channels

    def has_schema(self, name: str) -> bool:
        """Whether the schema ``name`` is registered already."""
        return name in self._schemas

    def register_schema(self, name: str, data: bytes) -> int:
        """Register the schema ``name`` with these bytes (instead of ``schema_data``'s); its id."""
        with self.lock:
            sid = self._writer.register_schema(name=name, encoding=self._schema_encoding, data=data)
            self._schemas[name] = sid
            return sid

    def write(
        self, topic: str, schema: str, t_ns: int, data: bytes, metadata: dict[str, str] | None = None
    ) -> None:
        """A message on ``topic`` at log time ``t_ns`` (integer nanoseconds, negative: 0), its
        channel (with ``metadata``) and schema registered on first use. After :meth:`close`,
        or on an error, the message is counted as dropped."""
        t = max(0, int(t_ns))
        with self.lock:
            if self._closed:
                self._dropped += 1
                return
            try:
                cid = self._channel(topic, schema, metadata)
                self._writer.add_message(channel_id=cid, log_time=t, data=data, publish_time=t)
            except Exception as exc:  # a full disk must not bring down the flight
                self.drop(f"flight log write failed on {topic}: {exc}")
                return
            self._messages += 1
            self._dirty = True

    def drop(self, why: str, count: bool = True) -> None:
        """Note a message not written (``count``) or a failed flush: the first is logged."""
        if count:
            self._dropped += 1
        if not self._error_logged:
            self._error_logged = True
            self._log.error("%s: %s (further errors are counted, not logged)", self.path, why)

    # ---------------------------------------------------------------------- lifecycle

    def start_timer(self, interval_s: float) -> None:
        """End the open chunk now, then every ``interval_s`` wall seconds (if anything was
        written since) end it and fsync the file, on a daemon thread (0: no thread)."""
        with self.lock:
            self._flush_all()
        if interval_s > 0:
            self._thread = threading.Thread(
                target=self._flush_loop, args=(float(interval_s),), name="mcap-flush", daemon=True
            )
            self._thread.start()

    def flush(self) -> None:
        """End the open chunk and flush and fsync the file now."""
        with self.lock:
            if self._closed:
                return
            self._flush_all()
            fd = self._file.fileno()
            try:
                os.fsync(fd)
            except OSError as exc:
                self.drop(f"flight log fsync failed: {exc}", count=False)

    def close(self) -> None:
        """Stop the timer, finish the file (summary and index) and close it; idempotent."""
        with self.lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        with self.lock:
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()

    def stats(self) -> dict[str, Any]:
        """``messages`` written, ``bytes`` in the file so far, ``dropped`` (not written: after
        :meth:`close` or on a write error), ``channels``, ``timer_flushes``, ``closed``."""
        with self.lock:
            size = self._file.tell() if not self._file.closed else self.path.stat().st_size
            return {
                "messages": self._messages,
                "bytes": int(size),
                "dropped": self._dropped,
                "channels": len(self._channels),
                "timer_flushes": self._timer_flushes,
                "closed": self._closed,
            }

    # -------------------------------------------------------------------------- inside

    def _flush_loop(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            try:
                with self.lock:
                    if self._closed or not self._dirty:
                        continue
                    self._flush_all()
                    self._timer_flushes += 1
                    fd = self._file.fileno()
                os.fsync(fd)  # outside the lock: writers go on while the disk catches up
            except (OSError, ValueError) as exc:
                self.drop(f"flight log flush failed: {exc}", count=False)

    def _flush_all(self) -> None:
        self._writer.flush()  # ends the chunk in progress and flushes the file
        self._dirty = False

    def _channel(self, topic: str, schema: str, metadata: dict[str, str] | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self.register_schema(schema, self._schema_data(schema))
            cid = self._writer.register_channel(
                topic=topic, message_encoding=self._message_encoding, schema_id=sid, metadata=metadata or {}
            )
            self._channels[topic] = cid
        return cid
