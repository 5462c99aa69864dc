"""The sans-IO MAVLink transport (fleet/mavlink.py) on pymavlink's generated codec."""

from __future__ import annotations

import itertools
import secrets
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import fleet.mavlink
from fleet.mavlink import MAX_SIGNING_STREAMS, MavLink, signing_timestamp

M = mavlink2


def _heartbeat():
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3)


def test_every_packed_message_takes_the_next_sequence_number() -> None:
    vehicle, gcs = MavLink(7, 1), MavLink(255, 190)
    seqs = [gcs.feed(vehicle.pack(_heartbeat()))[0].get_seq() for _ in range(300)]
    assert seqs == [k % 256 for k in range(300)]  # wraps at 256, as MAVLink's loss counting expects
    assert vehicle.mav.total_packets_sent == 300


def test_garbage_and_a_truncated_packet_are_counted_and_leave_no_state() -> None:
    vehicle, gcs = MavLink(7, 1), MavLink(255, 190)
    good = vehicle.pack(_heartbeat())
    assert gcs.feed(b"\x00\x01garbage\xfd") == []
    assert gcs.feed(good[:-3]) == []
    assert gcs.stats.truncated >= 1
    msgs = gcs.feed(vehicle.pack(_heartbeat()))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert msgs[0].get_srcSystem() == 7


def test_a_udpout_link_takes_only_its_vehicles_datagrams() -> None:
    """Real UDP on loopback: a datagram from any other address (another vehicle still sending
    telemetry to a reused local port; with over 255 vehicles system ids repeat) is dropped
    and counted, the vehicle's own is read."""
    import socket
    import time

    from fleet.mavconn import MavConnection

    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    impostor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    impostor.bind(("127.0.0.1", 0))
    conn = MavConnection(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", 255, 190)
    try:
        hb = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        assert conn.send(hb)
        vehicle.settimeout(2.0)
        _, ours = vehicle.recvfrom(65535)
        impostor.sendto(MavLink(7, 1).pack(hb), ours)
        vehicle.sendto(MavLink(1, 1).pack(hb), ours)
        got: list = []
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            got = conn.receive()
            time.sleep(0.01)
        assert [m.get_srcSystem() for m in got] == [1]
        assert conn.link.stats.foreign == 1 and conn.link.stats.rejected == 1
    finally:
        conn.close()
        vehicle.close()
        impostor.close()


# --- signing: the HMAC first, then the stream's state --------------------------------------------


def _signed_timestamp(packet: bytes) -> int:
    low, high = struct.unpack("<IH", packet[-12:-6])
    return low + (high << 32)


def test_a_forged_datagram_moves_no_signing_state_and_the_link_stays_open() -> None:
    """pymavlink records a stream's timestamp before checking the HMAC: one datagram without
    the key, on the gcs's stream with timestamp 2**48 - 1, made every genuine packet after it a
    replay. Forged datagrams on new streams grew the table without bound."""
    key = secrets.token_bytes(32)
    gcs, vehicle = MavLink(255, 190, key), MavLink(1, 1, key)
    assert len(vehicle.feed(gcs.pack(_heartbeat()))) == 1
    table = dict(vehicle.mav.signing.stream_timestamps)
    clock = vehicle.mav.signing.timestamp
    forger = MavLink(255, 190, secrets.token_bytes(32))  # the gcs's ids, not its key
    forger.mav.signing.timestamp = 2**48 - 2
    assert vehicle.feed(forger.pack(_heartbeat())) == []
    for sysid in range(1, 256):  # new stream keys, none with the key
        assert vehicle.feed(MavLink(sysid, 77, secrets.token_bytes(32)).pack(_heartbeat())) == []
    assert vehicle.stats.bad_signature == 256
    assert vehicle.mav.signing.stream_timestamps == table
    assert vehicle.mav.signing.timestamp == clock
    for _ in range(5):  # the genuine stream is still answered
        assert [m.get_type() for m in vehicle.feed(gcs.pack(_heartbeat()))] == ["HEARTBEAT"]


def test_a_replay_is_refused_and_the_stream_table_is_bounded() -> None:
    key = secrets.token_bytes(32)
    gcs, vehicle = MavLink(255, 190, key), MavLink(1, 1, key)
    packet = gcs.pack(_heartbeat())
    assert len(vehicle.feed(packet)) == 1
    assert vehicle.feed(packet) == []  # the same timestamp again
    assert len(vehicle.feed(gcs.pack(_heartbeat()))) == 1
    for k in range(MAX_SIGNING_STREAMS + 300):  # key holders on many streams
        assert len(vehicle.feed(MavLink(1 + k % 255, 1 + k // 255, key).pack(_heartbeat()))) == 1
    assert len(vehicle.mav.signing.stream_timestamps) == MAX_SIGNING_STREAMS
    assert len(vehicle.feed(gcs.pack(_heartbeat()))) == 1  # the oldest forgotten, a new one taken


def test_the_signing_timestamp_follows_the_wall_clock() -> None:
    """mavlink.io: the timestamp is the time since 2015 in 10 µs units (pymavlink adds one per
    packet from the link's start)."""
    link = MavLink(255, 190, secrets.token_bytes(32))
    before = signing_timestamp()
    time.sleep(0.05)
    stamps = [_signed_timestamp(link.pack(_heartbeat())) for _ in range(50)]
    assert stamps[0] >= before + 5_000
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert abs(stamps[-1] - signing_timestamp()) < 100_000


def _frame(msg_id: int, payload: bytes, seq: int, sysid: int, compid: int, compat: int) -> bytes:
    """An unsigned MAVLink 2 frame of ``payload`` (trailing zeros trimmed, as senders do)."""
    payload = payload.rstrip(b"\x00") or payload[:1]
    head = bytes((0xFD, len(payload), 0, compat, seq, sysid, compid)) + msg_id.to_bytes(3, "little")
    crc = mavlink2.x25crc(head[1:] + payload + bytes((mavlink2.mavlink_map[msg_id].crc_extra,))).crc
    return head + payload + crc.to_bytes(2, "little")


def _seen(msgs: list) -> list:
    """What a caller can read of each message: its type, fields (repr: NaN equals NaN) and header."""
    return [
        (
            m.get_type(),
            repr([getattr(m, f) for f in m.get_fieldnames()]),
            (m.get_msgId(), m.get_seq(), m.get_srcSystem(), m.get_srcComponent(), m.get_signed()),
            (m.get_header().mlen, m.get_header().compat_flags, m.get_header().incompat_flags),
            bytes(m.get_msgbuf()),
            bytes(m.get_payload()),
            m.get_crc(),
        )
        for m in msgs
    ]


@settings(max_examples=400, deadline=None)
@given(
    msg_id=st.sampled_from(sorted(mavlink2.mavlink_map)),
    data=st.data(),
    header=st.tuples(*(st.integers(0, 255) for _ in range(4))),
    spoil=st.one_of(st.none(), st.tuples(st.integers(0, 300), st.integers(1, 255))),
)
def test_the_fast_decode_reads_every_datagram_as_pymavlinks_parser(
    msg_id: int, data, header: tuple[int, int, int, int], spoil: tuple[int, int] | None
) -> None:
    """Any message type, any payload (NaNs, odd text, trimmed zeros), spoiled or not: a link
    reads what pymavlink's own parser reads and counts the same."""
    size = mavlink2.mavlink_map[msg_id].unpacker.size
    payload = data.draw(st.binary(min_size=size, max_size=size + 8))
    datagram = bytearray(_frame(msg_id, payload[:size], *header))
    if spoil is not None and spoil[0] < len(datagram):
        datagram[spoil[0]] ^= spoil[1]
    fast = MavLink(1, 1)
    got = fast.feed(bytes(datagram))
    with pytest.MonkeyPatch.context() as m:
        m.setattr(fleet.mavlink, "_decode_one", lambda _d: None)
        slow = MavLink(1, 1)
        expected = slow.feed(bytes(datagram))
    assert _seen(got) == _seen(expected)
    assert fast.stats == slow.stats


def test_the_fast_decode_takes_the_common_datagrams() -> None:
    """The fast path is taken (not only agreed with): a position target decodes without
    pymavlink's parser, a signed link never uses it."""
    gcs = MavLink(255, 190)
    target = M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0xDF8, 1.0, 2.0, -5.0, 0, 0, 0, 0, 0, 0, 0.5, 0
    )
    msg = fleet.mavlink._decode_one(gcs.pack(target))
    assert msg is not None and (msg.x, msg.y, msg.z, msg.yaw) == (1.0, 2.0, -5.0, 0.5)
    assert fleet.mavlink._decode_one(gcs.pack(_heartbeat())[:-1]) is None
    text = gcs.pack(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"Guided setpoints resumed"))
    param = gcs.pack(M.MAVLink_param_value_message(b"WPNAV_SPEED", 1000.0, M.MAV_PARAM_TYPE_REAL32, 900, 3))
    for datagram in (text, param):
        decoded = fleet.mavlink._decode_one(datagram)
        assert decoded is not None
        assert _seen([decoded]) == _seen(mavlink2.MAVLink(None).parse_buffer(datagram))
    assert fleet.mavlink._decode_one(param).param_id == "WPNAV_SPEED"


@settings(max_examples=400, deadline=None)
@given(
    msg_id=st.sampled_from(sorted(mavlink2.mavlink_map)),
    data=st.data(),
    ids=st.tuples(st.integers(1, 255), st.integers(0, 255), st.integers(0, 600)),
)
def test_packing_gives_pymavlinks_bytes_and_state(msg_id: int, data, ids: tuple[int, int, int]) -> None:
    """Any message type with any field values (read off a random payload): a link's packet, the
    message's own record of it and the sender's counters are pymavlink's, sequence wrap included."""
    size = mavlink2.mavlink_map[msg_id].unpacker.size
    frame = _frame(msg_id, data.draw(st.binary(min_size=size, max_size=size)), 0, 1, 1, 0)
    decoded = mavlink2.MAVLink(None).parse_buffer(frame)
    assert decoded and decoded[0].get_type() != "BAD_DATA"
    msg = decoded[0]
    sysid, compid, sent_before = ids
    ours, theirs = MavLink(sysid, compid), MavLink(sysid, compid)
    ours.mav.seq = theirs.mav.seq = sent_before % 256
    packet = ours.pack(msg)
    seen = (bytes(msg.get_msgbuf()), bytes(msg.get_payload()), msg.get_crc(), vars(msg.get_header()))
    theirs.mav.send(msg)
    expected = theirs._sink.take()
    assert packet == expected
    assert seen == (bytes(msg.get_msgbuf()), bytes(msg.get_payload()), msg.get_crc(), vars(msg.get_header()))
    for counter in ("seq", "total_packets_sent", "total_bytes_sent"):
        assert getattr(ours.mav, counter) == getattr(theirs.mav, counter)


def test_packing_takes_the_fast_way_for_telemetry() -> None:
    lpn = M.MAVLink_local_position_ned_message(1234, 1.0, -2.0, -10.0, 0.5, 0.0, 0.0)
    link = MavLink(7, 1)
    assert link._pack_unsigned(lpn) is not None
    assert link._pack_unsigned(M.MAVLink_statustext_message(6, b"text")) is None  # pymavlink's
