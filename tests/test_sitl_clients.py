"""Clients not written here fly a sitl vehicle: a plain pymavlink (mavutil) script, MAVSDK and
MAVProxy, stock ground-station tools. Connect, see it, GUIDED, arm, take off, fly to a local
target, land, with correct telemetry throughout. The sitl runs as a user starts it alone,
``sitl --fleet F``, with no Zenoh router anywhere (its world sensor keeps trying to attach), as
ArduPilot's SITL flies standalone."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from support import Process, free_tcp_port, free_udp_base, write_fleet

SPEEDUP = 3.0


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    tmp = tmp_path_factory.mktemp("clients")
    base = free_udp_base(9)
    fleet = write_fleet(tmp / "fleet.toml", base, layers=1, router_port=free_tcp_port())
    proc = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet), "--zenoh-timeout-s", "1", "--speedup", str(SPEEDUP)],
        tmp / "sitl.log",
    )
    time.sleep(1.0)
    try:
        yield base
    finally:
        assert proc.stop() == 0, proc.log()


@pytest.mark.slow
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


@pytest.mark.slow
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


def _mavproxy() -> str | None:
    """MAVProxy's launcher: ``$COVERNET_MAVPROXY``, else ``mavproxy.py`` on the PATH. It is not a
    test extra (its install pulls in OpenCV, about 1.6 GB)."""
    import os
    import shutil

    return os.environ.get("COVERNET_MAVPROXY") or shutil.which("mavproxy.py")


@pytest.mark.skipif(_mavproxy() is None, reason="MAVProxy not installed (set COVERNET_MAVPROXY)")
def test_mavproxy_flies_a_vehicle(sitl: int, tmp_path) -> None:
    """MAVProxy, typed at as an operator would: GUIDED, arm, take off, land; it reads ArduCopter's
    mode names from the heartbeat, the acks and the autopilot's messages."""
    import os
    import signal
    import subprocess

    port = sitl + 10 * 6  # agent 7
    log_path = tmp_path / "mavproxy.log"
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [_mavproxy(), f"--master=udpout:127.0.0.1:{port}", "--state-basedir", str(tmp_path)],
            stdin=subprocess.PIPE,
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
        )
    try:

        def expect(text: str, timeout_s: float) -> None:
            deadline = time.monotonic() + timeout_s
            while text not in log_path.read_text(errors="replace") and time.monotonic() < deadline:
                time.sleep(0.2)
            assert text in log_path.read_text(errors="replace"), log_path.read_text(errors="replace")[-3000:]

        def type_line(line: str) -> None:
            proc.stdin.write((line + "\n").encode())
            proc.stdin.flush()

        expect("Mode STABILIZE", 20.0)  # ArduCopter's names, not Mode(0x..)
        type_line("mode GUIDED")
        expect("Mode GUIDED", 10.0)
        type_line("arm throttle")
        expect("ARMED", 10.0)
        type_line("takeoff 8")
        expect("Takeoff complete", 30.0)
        type_line("mode LAND")
        expect("DISARMED", 40.0)
        text = log_path.read_text(errors="replace")
        assert "DO_SET_MODE: ACCEPTED" in text and "NAV_TAKEOFF: ACCEPTED" in text
        assert "fence breach" not in text.lower()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(10)
