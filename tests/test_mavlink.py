"""The sans-IO MAVLink transport (fleet/mavlink.py) on pymavlink's generated codec."""

from __future__ import annotations

import itertools
import secrets
import struct
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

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
