"""Clients not written here fly a sitl vehicle: a plain pymavlink (mavutil) script and MAVSDK,
a stock ground-station library. Connect, see it, GUIDED, arm, take off, fly to a local target,
land, with correct telemetry throughout."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from support import Process, free_udp_base, write_fleet

SPEEDUP = 3.0


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    tmp = tmp_path_factory.mktemp("clients")
    base = free_udp_base(9)
    fleet = write_fleet(tmp / "fleet.toml", base, layers=1)
    proc = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet), "--no-world", "--speedup", str(SPEEDUP)], tmp / "sitl.log"
    )
    time.sleep(1.0)
    try:
        yield base
    finally:
        assert proc.stop() == 0, proc.log()


def test_plain_pymavlink_script_flies_a_vehicle(sitl: int) -> None:
    from pymavlink import mavutil

    port = sitl + 10 * 4  # agent 5, the core
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    try:
        deadline = time.monotonic() + 10
        hb = None
        while hb is None and time.monotonic() < deadline:
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None and m.target_system == 5
        assert m.flightmode == "STABILIZE"  # pymavlink maps ArduCopter's mode numbers
        m.set_mode("GUIDED")
        assert m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3).result == 0
        m.arducopter_arm()
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert (
            ack is not None
            and ack.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            and ack.result == 0
        )
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not m.motors_armed():
            m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert m.motors_armed()
        m.mav.command_long_send(
            m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 8
        )
        alt = None
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            msg = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            if msg is not None and msg.relative_alt > 7700:
                alt = msg.relative_alt
                break
        assert alt is not None
        mask = 0b110111111000
        deadline = time.monotonic() + 20
        reached = False
        while time.monotonic() < deadline and not reached:
            m.mav.set_position_target_local_ned_send(
                0,
                m.target_system,
                1,
                mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                mask,
                6,
                -4,
                -8,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.3)
            reached = (
                msg is not None and abs(msg.x - 6) < 0.1 and abs(msg.y + 4) < 0.1 and abs(msg.z + 8) < 0.1
            )
        assert reached
        m.set_mode("LAND")
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and m.motors_armed():
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert not m.motors_armed()
    finally:
        m.close()


def test_mavsdk_flies_a_vehicle(sitl: int) -> None:
    import mavsdk  # a test extra: the stock client must be there, not skipped
    from mavsdk.plugins.action.action import Action
    from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState, Telemetry

    port = sitl + 10 * 5  # agent 6
    instance = mavsdk.Mavsdk(
        mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    )
    try:
        assert instance.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        system = instance.first_autopilot(10.0)
        assert system is not None
        action, telemetry, offboard = Action(system), Telemetry(system), Offboard(system)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not telemetry.health().is_armable:
            time.sleep(0.2)
        health = telemetry.health()
        assert health.is_global_position_ok and health.is_home_position_ok and health.is_armable
        assert telemetry.flight_mode() == FlightMode.STABILIZED
        action.set_takeoff_altitude(8.0)
        action.arm()
        action.takeoff()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and telemetry.position().relative_altitude_m < 7.7:
            time.sleep(0.2)
        assert telemetry.position().relative_altitude_m >= 7.7
        assert telemetry.in_air()
        offboard.set_position_ned(PositionNedYaw(-5.0, 7.0, -8.0, 0.0))
        offboard.start()
        deadline = time.monotonic() + 20
        pos = None
        while time.monotonic() < deadline:
            offboard.set_position_ned(PositionNedYaw(-5.0, 7.0, -8.0, 0.0))
            pos = telemetry.position_velocity_ned().position
            if abs(pos.north_m + 5) < 0.1 and abs(pos.east_m - 7) < 0.1 and abs(pos.down_m + 8) < 0.1:
                break
            time.sleep(0.1)
        assert abs(pos.north_m + 5) < 0.1 and abs(pos.east_m - 7) < 0.1, pos
        assert telemetry.flight_mode() == FlightMode.OFFBOARD  # GUIDED, as MAVSDK names it
        offboard.stop()
        action.land()
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and telemetry.armed():
            time.sleep(0.2)
        assert not telemetry.armed()
        assert telemetry.landed_state() == LandedState.ON_GROUND
    finally:
        instance.destroy()
