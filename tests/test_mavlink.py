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
