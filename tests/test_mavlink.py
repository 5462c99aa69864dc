"""The sans-IO MAVLink transport (fleet/mavlink.py) on pymavlink's generated codec."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet.mavlink import MavLink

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
