"""A sans-IO MAVLink 2 link on pymavlink's generated codec.

No sockets here: :class:`MavLink` turns datagrams into messages (counting everything it
drops) and messages into bytes, with its own sequence numbers and, when given a key, MAVLink 2
signing. The generated dialect is imported directly, so nothing depends on ``mavutil``'s
``MAVLINK20`` environment switch.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: MAVLink 2 signing timestamps count 10 microsecond units from 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400
#: Signed streams (link id, system, component) whose last timestamp a receiver keeps; past it
#: the stream heard least recently is forgotten. Only packets that carry a valid signature
#: open a stream, so the table holds the key's holders, never an attacker's inventions.
MAX_SIGNING_STREAMS = 1024
#: A new stream's first timestamp may lag the receiver's clock by this much (MAVLink's rule).
NEW_STREAM_LAG = 6000 * 1000
#: fastcrc's CRC-16/MCRF4XX as pymavlink itself uses it; without it no datagram takes the fast path
_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)
_HEADER = struct.Struct("<BBBBBBBHB")


def signing_timestamp(now_unix_s: float | None = None) -> int:
    """The current MAVLink 2 signing timestamp."""
    now = time.time() if now_unix_s is None else now_unix_s
    return int((now - SIGNING_EPOCH_UNIX_S) * 100_000)


@dataclass
class LinkStats:
    """What a link received and what it dropped, by reason."""

    datagrams: int = 0
    messages: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    unknown_id: int = 0
    truncated: int = 0
    skipped: int = 0
    #: datagrams from another address than the vehicle's (a udpout link), not parsed
    foreign: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return self.bad_data + self.bad_signature + self.unknown_id + self.truncated + self.foreign


class _Codec(mavlink2.MAVLink):
    """pymavlink's codec with the C reference's order of signature checks.

    pymavlink records a stream's timestamp before it checks the HMAC, so one forged datagram
    with timestamp 2**48 - 1 on a genuine stream makes every later genuine packet a replay.
    Here the HMAC is checked first (in constant time), and only a packet that carries it moves
    any state: the stream's timestamp, the stream table and the link's own clock."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        digest = hashlib.sha256(signing.secret_key)
        digest.update(msgbuf[:-6])
        if not hmac.compare_digest(digest.digest()[:6], bytes(msgbuf[-6:])):
            return False
        low, high = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = low + (high << 32)
        streams = signing.stream_timestamps
        key = (msgbuf[-13], srcSystem, srcComponent)
        last = streams.pop(key, None)
        if last is not None and timestamp <= last:
            streams[key] = last
            return False  # a replay (or a packet reordered behind a newer one)
        if last is None and timestamp + NEW_STREAM_LAG < signing.timestamp:
            return False  # a new stream that starts over a minute in the past
        streams[key] = timestamp  # re-inserted: the dict's order is the streams' recency
        while len(streams) > MAX_SIGNING_STREAMS:
            del streams[next(iter(streams))]
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


@dataclass(frozen=True)
class _Layout:
    """How one message type's payload unpacks (a type without arrays; see :func:`_layout`)."""

    cls: type
    fieldnames: tuple[str, ...]
    crc_extra: bytes
    unpacker: object
    size: int
    orders: tuple[int, ...]
    has_text: bool


_LAYOUTS: dict[int, _Layout | None] = {}


def _layout(msg_id: int) -> _Layout | None:
    """The layout of a message id, or None when pymavlink's own decode must do it (unknown
    ids, and types with arrays, whose fields pymavlink regroups)."""
    if msg_id not in _LAYOUTS:
        cls = mavlink2.mavlink_map.get(msg_id)
        if cls is None or sum(cls.lengths) != len(cls.lengths):
            _LAYOUTS[msg_id] = None
        else:
            _LAYOUTS[msg_id] = _Layout(
                cls=cls,
                fieldnames=tuple(cls.ordered_fieldnames),
                crc_extra=bytes((cls.crc_extra,)),
                unpacker=cls.unpacker,
                size=cls.unpacker.size,
                orders=tuple(cls.orders),
                has_text="s" in cls.unpacker.format,
            )
    return _LAYOUTS[msg_id]


def _decode_one(datagram: bytes):
    """The one unsigned MAVLink 2 message that fills ``datagram`` exactly, decoded as pymavlink's
    ``decode`` does, or None for anything else (which then takes pymavlink's parser: the
    common case costs a third of it, and everything else is handled exactly as before)."""
    if len(datagram) < 12 or datagram[0] != 0xFD or datagram[2] != 0 or _MCRF4XX is None:
        return None
    n = datagram[1]
    if len(datagram) != n + 12:
        return None
    msg_id = datagram[7] | datagram[8] << 8 | datagram[9] << 16
    layout = _LAYOUTS[msg_id] if msg_id in _LAYOUTS else _layout(msg_id)
    if layout is None:
        return None
    crc = datagram[-2] | datagram[-1] << 8
    if _MCRF4XX(datagram[1:-2] + layout.crc_extra, 0xFFFF) != crc:
        return None
    payload = datagram[10:-2]
    if n < layout.size:
        payload += bytes(layout.size - n)  # MAVLink 2 trims trailing zeros
    elif n > layout.size:
        payload = payload[: layout.size]
    try:
        t = layout.unpacker.unpack(payload)
        fields = [t[i] for i in layout.orders]
        if layout.has_text:
            fields = [f.rstrip(b"\x00") if isinstance(f, bytes) else f for f in fields]
        msg = layout.cls(*fields)
    except Exception:
        return None
    msg._signed = False
    msg._msgbuf = bytearray(datagram)
    msg._payload = msg._msgbuf[6:-2]
    msg._crc = crc
    msg._header = mavlink2.MAVLink_header(msg_id, 0, datagram[3], n, datagram[4], datagram[5], datagram[6])
    return msg


class _Sink:
    """The file pymavlink's send() writes to: it keeps the last packet for the caller, who owns
    the socket (this transport is sans-IO)."""

    def __init__(self) -> None:
        self._packet = b""

    def write(self, packet: bytes) -> None:
        self._packet = packet

    def take(self) -> bytes:
        packet, self._packet = self._packet, b""
        return packet


class MavLink:
    """One end of a MAVLink 2 link.

    Args:
        system_id, component_id: this end's ids (1..255; the ground station is 255).
        signing_key: a 32-byte secret; with one, outgoing messages are signed and incoming
            ones must carry a valid, fresh signature (replays are refused by their timestamp).
        link_id: this end's signing link id.
    """

    def __init__(
        self, system_id: int, component_id: int = 1, signing_key: bytes | None = None, link_id: int = 0
    ) -> None:
        self._sink = _Sink()
        #: the sending end (sequence, counters, signing); parsing has its own, see feed()
        self.mav = _Codec(self._sink, srcSystem=system_id, srcComponent=component_id)
        self.stats = LinkStats()
        self._rx = self._parser()
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink 2 signing key has 32 bytes")
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp()
            self.mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False

    @property
    def system_id(self) -> int:
        return self.mav.srcSystem

    @property
    def signed(self) -> bool:
        return self.mav.signing.secret_key is not None

    def feed(self, datagram: bytes, stream: bool = False, wanted: frozenset[int] | None = None) -> list:
        """Parse one datagram (or, with ``stream``, the next bytes of a TCP or serial stream).

        ``wanted`` (message ids): an unsigned datagram that holds exactly one MAVLink 2 message
        of another id is counted and skipped without decoding it (telemetry a client does not
        use costs no parse).

        Returns:
            The valid messages of known types it held, in order. Garbage, bad CRCs, bad or
            missing signatures (on a signed link), unknown message ids and a truncated tail are
            dropped and counted in :attr:`stats`; a datagram never leaves state behind.
        """
        self.stats.datagrams += 1
        if (
            wanted is not None
            and not stream
            and len(datagram) >= 12
            and datagram[0] == 0xFD
            and datagram[2] == 0
        ):
            if (
                len(datagram) == datagram[1] + 12
                and (datagram[7] | datagram[8] << 8 | datagram[9] << 16) not in wanted
            ):
                self.stats.skipped += 1
                return []
        if not stream and self.mav.signing.secret_key is None:
            msg = _decode_one(datagram)
            if msg is not None:
                self.stats.messages += 1
                kind = msg.get_type()
                self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
                return [msg]
        out = []
        try:
            msgs = self._rx.parse_buffer(datagram) or []
        except Exception:
            msgs = []
            self.stats.bad_data += 1
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")):
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
            elif kind.startswith("UNKNOWN_"):
                self.stats.unknown_id += 1
            else:
                out.append(msg)
                self.stats.messages += 1
                self.stats.by_type[kind] = self.stats.by_type.get(kind, 0) + 1
        if stream:
            return out
        if self._rx.buf_len() > 0:
            # UDP datagrams are self-contained: a partial packet must not swallow the next one
            self.stats.truncated += 1
            self._rx = self._parser()
        return out

    def _parser(self) -> _Codec:
        """A fresh parser that checks signatures against this end's signing state."""
        rx = _Codec(None, srcSystem=self.mav.srcSystem, srcComponent=self.mav.srcComponent)
        rx.robust_parsing = True
        rx.signing = self.mav.signing
        return rx

    def pack(self, msg) -> bytes:
        """Encode a message (with this end's next sequence number, signed if the link is)."""
        signing = self.mav.signing
        if signing.sign_outgoing:
            # the timestamp follows the wall clock (mavlink.io), never behind what was sent
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        else:
            packet = self._pack_unsigned(msg)
            if packet is not None:
                return packet
        # send() packs, advances the sequence and counts; the sink hands the bytes back
        self.mav.send(msg)
        return self._sink.take()

    def _pack_unsigned(self, msg) -> bytes | None:
        """``mav.send(msg)`` of an unsigned link, the same bytes and the same state for a third
        of its cost; None for a type whose payload pymavlink must pack itself (arrays, text)."""
        msg_id = getattr(type(msg), "id", None)
        layout = None if msg_id is None or _MCRF4XX is None else _layout(msg_id)
        if layout is None or layout.has_text or type(msg) is not layout.cls:
            return None
        mav = self.mav
        full = layout.unpacker.pack(*[getattr(msg, name) for name in layout.fieldnames])
        payload = full.rstrip(b"\x00") or full[:1]  # MAVLink 2 trims trailing zeros
        seq, n = mav.seq, len(payload)
        head = _HEADER.pack(
            0xFD, n, 0, 0, seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16
        )
        crc = _MCRF4XX(head[1:] + payload + layout.crc_extra, 0xFFFF)
        packet = head + payload + crc.to_bytes(2, "little")
        msg._payload = payload
        msg._header = mavlink2.MAVLink_header(msg_id, 0, 0, n, seq, mav.srcSystem, mav.srcComponent)
        msg._msgbuf = bytearray(packet)
        msg._crc = crc
        mav.seq = (seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(packet)
        return packet
