"""The sitl fleet over real UDP on loopback: every behaviour of the issue, asserted on the
answers a ground station gets. One sitl process serves the module; each test flies its own
vehicle so tests do not disturb each other."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from support import MavClient, Process, free_udp_base, write_fleet

M = mavlink2
GUIDED, LOITER, RTL, LAND, BRAKE, STABILIZE, AUTO = 4, 5, 6, 9, 17, 0, 3
SPEEDUP = 4.0


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Process, int]]:
    tmp = tmp_path_factory.mktemp("sitl")
    base = free_udp_base(9)
    fleet = write_fleet(tmp / "fleet.toml", base, layers=1)
    proc = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet), "--no-world", "--speedup", str(SPEEDUP)], tmp / "sitl.log"
    )
    try:
        probe = MavClient(base)
        probe.connect(15.0)
        probe.close()
        yield proc, base
    finally:
        code = proc.stop()
        assert code == 0, proc.log()


def client(sitl: tuple[Process, int], agent: int) -> MavClient:
    _, base = sitl
    c = MavClient(base + 10 * (agent - 1))
    c.connect()
    return c


def fly_up(c: MavClient, altitude_m: float = 10.0) -> None:
    assert c.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m).result == M.MAV_RESULT_ACCEPTED
    pos = c.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > (altitude_m - 0.3) * 1000, 20.0)
    assert pos is not None, "did not reach the takeoff altitude"


def test_heartbeat_identifies_an_arducopter(sitl) -> None:
    c = client(sitl, 3)
    hb = c.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 3)
    assert hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == STABILIZE and hb.system_status == M.MAV_STATE_STANDBY
    c.close()


def test_two_clients_both_get_telemetry(sitl) -> None:
    a, b = client(sitl, 2), client(sitl, 2)
    assert a.wait("LOCAL_POSITION_NED") is not None
    assert b.wait("LOCAL_POSITION_NED") is not None
    # a command from one is acked to that one only, addressed to its ids
    ack = a.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert a.wait("AUTOPILOT_VERSION") is not None
    a.close()
    b.close()


def test_modes_by_set_mode_and_do_set_mode(sitl) -> None:
    c = client(sitl, 4)
    ack = c.command(M.MAV_CMD_DO_SET_MODE, 129, LOITER)  # MAVSDK's param1: custom + armed flags
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER) is not None
    c.send(M.MAVLink_set_mode_message(c.target_system, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, BRAKE))
    ack = c.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", lambda m: m.custom_mode == BRAKE) is not None
    # a mode this simulator does not fly is refused, never silent
    assert c.set_mode(AUTO).result == M.MAV_RESULT_FAILED
    assert c.now("HEARTBEAT").custom_mode == BRAKE
    assert c.set_mode(STABILIZE).result == M.MAV_RESULT_ACCEPTED
    c.close()


def test_arming_rules(sitl) -> None:
    c = client(sitl, 5)
    assert c.set_mode(LAND).result == M.MAV_RESULT_ACCEPTED
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_FAILED  # ArduCopter does not arm in LAND
    text = c.wait("STATUSTEXT", lambda m: "Mode not armable" in m.text)
    assert text is not None
    assert c.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED  # again: accepted
    hb = c.wait("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.system_status == M.MAV_STATE_ACTIVE
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED  # on the ground
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == M.MAV_RESULT_DENIED
    c.close()


@pytest.mark.slow
def test_takeoff_rules_then_flight_and_land(sitl) -> None:
    c = client(sitl, 6)
    takeoff = (M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)
    assert c.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
    assert c.command(*takeoff).result == M.MAV_RESULT_TEMPORARILY_REJECTED  # not armed
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan).result == M.MAV_RESULT_DENIED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, -5.0).result == M.MAV_RESULT_DENIED
    assert c.command(*takeoff).result == M.MAV_RESULT_ACCEPTED
    state = c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF)
    assert state is not None
    assert c.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9700, 20.0) is not None
    assert c.command(*takeoff).result == M.MAV_RESULT_TEMPORARILY_REJECTED  # already flying
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_DENIED  # disarm in flight
    # fly to a local target; LOCAL_POSITION_NED, GLOBAL_POSITION_INT and the echo agree
    start = c.now("LOCAL_POSITION_NED")
    north, east, down = start.x + 12.0, start.y - 8.0, -12.0
    deadline = time.monotonic() + 25.0
    reached = None
    while time.monotonic() < deadline and reached is None:
        c.goto_ned(north, east, down)
        reached = c.wait(
            "LOCAL_POSITION_NED",
            lambda m: abs(m.x - north) < 0.1 and abs(m.y - east) < 0.1 and abs(m.z - down) < 0.1,
            0.25,
        )
    assert reached is not None, "did not reach the position target"
    echo = c.now("POSITION_TARGET_LOCAL_NED")
    assert echo is not None and (echo.x, echo.y, echo.z) == pytest.approx((north, east, down), abs=1e-3)
    gpi = c.now("GLOBAL_POSITION_INT")
    assert gpi.relative_alt == pytest.approx(12000, abs=150)
    home = c.command(M.MAV_CMD_GET_HOME_POSITION)
    assert home.result == M.MAV_RESULT_ACCEPTED
    hp = c.wait("HOME_POSITION")
    # GLOBAL_POSITION_INT is home plus the local offset (1e-7 degrees ~ 1.1 cm)
    assert (gpi.lat - hp.latitude) * 1e-7 * 111_320 == pytest.approx(north, abs=0.3)
    assert c.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING) is not None
    disarmed = c.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60.0)
    assert disarmed is not None, "did not land and disarm"
    assert c.now("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    c.close()


@pytest.mark.slow
def test_velocity_target_and_guided_timeout_hold(sitl) -> None:
    c = client(sitl, 7)
    assert c.set_param("GUID_TIMEOUT", 1.0).param_value == pytest.approx(1.0)
    fly_up(c, 8.0)
    before = c.now("LOCAL_POSITION_NED")
    vel_mask = 0b110111000111
    end = time.monotonic() + 2.0 / SPEEDUP
    while time.monotonic() < end:
        c.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, c.target_system, 1, M.MAV_FRAME_LOCAL_NED, vel_mask, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        c.pump(0.05)
    moving = c.now("LOCAL_POSITION_NED")
    assert moving.vx > 1.0 and moving.x > before.x + 0.5
    # no more setpoints: after GUID_TIMEOUT (1 s simulated) the vehicle holds position
    text = c.wait("STATUSTEXT", lambda m: "timeout" in m.text, 5.0)
    assert text is not None
    c.pump(3.0 / SPEEDUP)
    a = c.now("LOCAL_POSITION_NED")
    c.pump(2.0 / SPEEDUP)
    b = c.now("LOCAL_POSITION_NED")
    assert abs(b.x - a.x) < 0.2 and abs(b.vx) < 0.2
    assert c.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", lambda m: m.custom_mode == RTL) is not None
    c.close()


@pytest.mark.slow
def test_message_rates_are_settable(sitl) -> None:
    c = client(sitl, 8)
    ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / 20)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c.pump(0.3)
    got = [m for m in c.pump(2.0) if m.get_type() == "LOCAL_POSITION_NED"]
    # time_boot_ms runs on the simulation clock, which a loaded machine may run behind real time
    boot_s = [m.time_boot_ms / 1000 for m in got]
    span_s = boot_s[-1] - boot_s[0]
    assert span_s > 0.4 * 2.0 * SPEEDUP
    assert (len(got) - 1) / span_s == pytest.approx(20.0, rel=0.1)
    # off, then a data stream group on again at 2 Hz
    assert (
        c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1).result
        == M.MAV_RESULT_ACCEPTED
    )
    c.pump(0.3)
    assert not [m for m in c.pump(1.0) if m.get_type() == "LOCAL_POSITION_NED"]
    c.send(M.MAVLink_request_data_stream_message(c.target_system, 1, M.MAV_DATA_STREAM_POSITION, 2, 1))
    c.pump(0.3)
    got = [m for m in c.pump(2.0) if m.get_type() == "LOCAL_POSITION_NED"]
    boot_s = [m.time_boot_ms / 1000 for m in got]
    assert len(got) >= 3
    assert (len(got) - 1) / (boot_s[-1] - boot_s[0]) == pytest.approx(2.0, rel=0.2)
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1e5).result == M.MAV_RESULT_UNSUPPORTED
    c.close()


def test_commands_are_always_answered(sitl) -> None:
    c = client(sitl, 9)
    ack = c.command(M.MAV_CMD_DO_MOTOR_TEST, 1, 0, 0, 0)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
    ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    # a command for another system is not for this vehicle: no ack
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 148, target=77, timeout_s=1.0) is None
    c.close()


def test_parameter_protocol(sitl) -> None:
    c = client(sitl, 1)
    c.send(M.MAVLink_param_request_list_message(c.target_system, 1))
    values = []
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        values += [m for m in c.pump(0.1) if m.get_type() == "PARAM_VALUE"]
        if values and len({m.param_index for m in values}) == values[0].param_count:
            break
    names = {m.param_id for m in values}
    assert {"FS_GCS_ENABLE", "GUID_TIMEOUT", "FENCE_ALT_MAX", "FENCE_RADIUS", "WPNAV_SPEED"} <= names
    assert c.param("SYSID_THISMAV").param_value == 1
    assert c.set_param("FENCE_RADIUS", 250.0).param_value == pytest.approx(250.0)
    assert c.set_param("FENCE_RADIUS", 5.0).param_value == pytest.approx(250.0)  # out of range: unchanged
    assert c.set_param("SYSID_THISMAV", 9).param_value == 1  # read-only
    assert c.set_param("FENCE_RADIUS", math.nan).param_value == pytest.approx(250.0)
    c.close()


@pytest.mark.slow
def test_geofence_keeps_targets_inside_and_acts_on_breach(sitl) -> None:
    c = client(sitl, 2)
    assert c.set_param("FENCE_RADIUS", 30.0).param_value == pytest.approx(30.0)
    fly_up(c, 15.0)
    # a target 60 m out is pulled inside the circle (radius - margin), as fence avoidance does
    deadline = time.monotonic() + 30.0 / SPEEDUP + 10.0
    while time.monotonic() < deadline:
        c.goto_ned(60.0, 0.0, -15.0)
        c.pump(0.2)
    pos = c.now("LOCAL_POSITION_NED")
    assert math.hypot(pos.x, pos.y) == pytest.approx(28.0, abs=0.3)
    assert c.now("HEARTBEAT").custom_mode == GUIDED
    # lowering the ceiling under the vehicle is a breach: RTL (or LAND near home), critical
    assert c.set_param("FENCE_ALT_MAX", 10.0).param_value == pytest.approx(10.0)
    assert c.wait("STATUSTEXT", lambda m: "Fence breach" in m.text, 10.0) is not None
    hb = c.wait("HEARTBEAT", lambda m: m.custom_mode in (RTL, LAND))
    assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL
    status = c.now("SYS_STATUS")
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    c.close()


def test_gcs_failsafe(sitl) -> None:
    c = client(sitl, 3)
    assert c.set_param("FS_GCS_ENABLE", 5).param_value == 5  # LAND on heartbeat loss
    assert c.set_param("FS_GCS_TIMEOUT", 3.0).param_value == pytest.approx(3.0)
    fly_up(c, 6.0)
    # keep reading but stop sending heartbeats: after 3 s simulated, the vehicle lands
    end = time.monotonic() + 8.0
    hb = None
    while time.monotonic() < end and hb is None:
        for m in c.pump(0.1):
            if m.get_type() == "HEARTBEAT" and m.custom_mode == LAND:
                hb = m
    assert hb is not None
    c.close()


def test_garbage_is_dropped_and_counted(sitl) -> None:
    proc, _ = sitl
    c = client(sitl, 4)
    good = c.link.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 0, 0, 0, 0, 3))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for junk in (b"\x00" * 40, bytes(range(256)), good[:7], bytes(bad_crc), b"\xfd\xff" + b"\x55" * 300):
        for _ in range(20):
            c.send_raw(junk)
    # a message for another system id, and one with absurd fields
    c.send(
        M.MAVLink_set_position_target_local_ned_message(
            0, 200, 1, 1, 0b110111111000, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    c.set_mode(GUIDED)
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.send(
        M.MAVLink_set_position_target_local_ned_message(
            0, c.target_system, 1, 1, 0b110111111000, math.nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    assert c.wait("STATUSTEXT", lambda m: "Setpoint refused" in m.text) is not None
    c.send(
        M.MAVLink_set_position_target_local_ned_message(
            0, c.target_system, 1, 1, 0b110111111000, 1e9, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    # the vehicle still answers, and the process is alive
    assert (
        c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
        == M.MAV_RESULT_ACCEPTED
    )
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert proc.alive()
    c.close()


@pytest.mark.slow
def test_a_client_past_the_limit_waits_for_a_silent_place(sitl) -> None:
    """With every place taken by clients heard within CLIENT_REPLACE_S, a newcomer gets nothing
    (neither obeyed nor answered); once one of them falls silent, the newcomer takes its place
    (short-lived tools come and go without exhausting the vehicle)."""
    from sitl.clients import CLIENT_REPLACE_S, MAX_CLIENTS

    time.sleep(CLIENT_REPLACE_S)  # earlier tests' clients of this vehicle fall silent
    held = [client(sitl, 8) for _ in range(MAX_CLIENTS)]
    late = MavClient(sitl[1] + 10 * 7)
    try:
        for c in held:
            c.heartbeat()
        with pytest.raises(TimeoutError):
            late.connect(timeout_s=1.5)
        time.sleep(CLIENT_REPLACE_S + 0.5)  # the held clients fall silent
        assert late.connect(timeout_s=3.0).get_srcSystem() == 8
        assert late.param("SYSID_THISMAV").param_value == 8
    finally:
        late.close()
        for c in held:
            c.close()


def test_sitl_cli_rejects_bad_input(tmp_path: Path) -> None:
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text('[fleet]\nname = "x"\n[mission]\nboundary = [[0,0],[1,0]]\ncore = [0,0]\nlayers = 1\n')
    out = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "--fleet", str(bad), "--no-world"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "mission.boundary" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow
def test_the_sitl_flies_without_a_router_and_attaches_the_world_when_one_comes(tmp_path: Path) -> None:
    """ArduPilot's SITL flies standalone: a stock client gets heartbeats at once, with no Zenoh
    router; the world sensor attaches once the router is up."""
    import json

    from support import free_tcp_port

    from fleet import keys
    from fleet.fleetfile import load
    from fleet.zsession import open_client

    base = free_udp_base(9)
    fleet_path = write_fleet(tmp_path / "fleet.toml", base, layers=1, router_port=free_tcp_port())
    fleet = load(fleet_path)
    sitl = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet_path), "--zenoh-timeout-s", "1"], tmp_path / "sitl.log"
    )
    router = None
    c = MavClient(base)
    try:
        assert c.connect(10.0).get_srcSystem() == 1  # no router anywhere
        assert c.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 15.0  # the world's first attempt gives up (1 s), the vehicles fly on
        while "the vehicles are served meanwhile" not in sitl.log() and time.monotonic() < deadline:
            c.pump(0.2)
        assert "the vehicles are served meanwhile" in sitl.log(), sitl.log()[-2000:]
        assert c.now("HEARTBEAT") is not None
        router = Process(["-m", "gcs", "router", "--fleet", str(fleet_path)], tmp_path / "router.log")
        session = open_client(fleet.zenoh.router, None, 20.0)
        try:
            zone = [[-10.0, -10.0], [10.0, -10.0], [0.0, 10.0]]
            answered = False
            deadline = time.monotonic() + 30.0
            while not answered and time.monotonic() < deadline:
                replies = session.get(
                    keys.world_targets(fleet.name), payload=json.dumps({"zone": zone}).encode(), timeout=2.0
                )
                answered = any(r.ok is not None for r in replies)
                time.sleep(0.3)
            assert answered, sitl.log()[-2000:]
        finally:
            session.close()
        assert c.now("HEARTBEAT").custom_mode == GUIDED  # served all along
    finally:
        c.close()
        assert sitl.stop() == 0, sitl.log()[-2000:]
        if router is not None:
            router.stop()


@pytest.mark.slow
def test_a_huge_zone_query_is_refused_and_the_vehicles_fly_on(tmp_path: Path) -> None:
    """A 30 MB query to the world sensor: refused before it is copied or parsed (it used to take
    the GIL from the physics for seconds), and the vehicle's telemetry keeps coming."""
    import threading

    from support import free_tcp_port

    from fleet import keys
    from fleet.fleetfile import load
    from fleet.zsession import open_client

    base = free_udp_base(9)
    fleet_path = write_fleet(tmp_path / "fleet.toml", base, layers=1, router_port=free_tcp_port())
    fleet = load(fleet_path)
    router = Process(["-m", "gcs", "router", "--fleet", str(fleet_path)], tmp_path / "router.log")
    sitl = Process(["-m", "sitl.cli", "--fleet", str(fleet_path)], tmp_path / "sitl.log")
    session = open_client(fleet.zenoh.router, None, 20.0)
    c = MavClient(base)
    answers: list[str] = []
    try:
        c.connect(10.0)
        zone = [[-10.0, -10.0], [10.0, -10.0], [0.0, 10.0]]
        small = ('{"zone": ' + str(zone) + "}").encode()
        deadline = time.monotonic() + 30.0  # the world attaches once it reaches the router
        while not [
            r for r in session.get(keys.world_targets(fleet.name), payload=small, timeout=2.0) if r.ok
        ]:
            assert time.monotonic() < deadline, sitl.log()[-2000:]
            time.sleep(0.3)
        payload = ('{"zone": ' + str(zone) + ', "pad": "' + "x" * 30_000_000 + '"}').encode()

        def attack() -> None:
            for r in session.get(keys.world_targets(fleet.name), payload=payload, timeout=10.0):
                answers.append(r.err.payload.to_string() if r.ok is None else "answered")

        stamps: list[float] = []
        thread = threading.Thread(target=attack)
        thread.start()
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            got = c.pump(0.02)
            if any(m.get_type() == "GLOBAL_POSITION_INT" for m in got):
                stamps.append(time.monotonic())
            c.heartbeat()
        thread.join(15.0)
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        assert len(stamps) > 10 and max(gaps) < 1.0, (len(stamps), max(gaps, default=None))
        assert answers and all("at most 4096" in a for a in answers), answers
    finally:
        c.close()
        session.close()
        assert sitl.stop() == 0, sitl.log()[-2000:]
        router.stop()


@pytest.mark.slow
def test_a_flood_of_heavy_zone_queries_never_holds_up_the_physics(tmp_path: Path) -> None:
    """Valid queries can be costly (a zone over the whole map of a large world answers every
    target): two clients asking them back to back must not starve the vehicles, whose
    telemetry keeps its rate (the sensor answers in its own process, not beside the physics)."""
    import threading

    import numpy as np
    from support import free_tcp_port

    from fleet import keys
    from fleet.fleetfile import load
    from fleet.zsession import open_client

    rng = np.random.default_rng(7)
    xy = rng.uniform(-45.0, 45.0, size=(200_000, 2))
    csv = tmp_path / "targets.csv"
    with csv.open("w") as fh:
        fh.write("x,y,z,intensity\n")
        np.savetxt(
            fh, np.column_stack([xy, np.zeros(len(xy)), np.full(len(xy), 0.5)]), fmt="%.3f", delimiter=","
        )
    base = free_udp_base(9)
    fleet_path = write_fleet(tmp_path / "fleet.toml", base, layers=1, router_port=free_tcp_port())
    fleet = load(fleet_path)
    router = Process(["-m", "gcs", "router", "--fleet", str(fleet_path)], tmp_path / "router.log")
    sitl = Process(
        [
            "-m",
            "sitl.cli",
            "--fleet",
            str(fleet_path),
            "--targets",
            str(csv),
            "--stats-json",
            str(tmp_path / "s.json"),
        ],
        tmp_path / "sitl.log",
    )
    session = open_client(fleet.zenoh.router, None, 20.0)
    c = MavClient(base)
    answered: list[int] = []
    stop = threading.Event()
    try:
        c.connect(10.0)
        whole = b'{"zone": [[-200.0, -200.0], [200.0, -200.0], [0.0, 200.0]]}'
        deadline = time.monotonic() + 30.0
        while not [
            r for r in session.get(keys.world_targets(fleet.name), payload=whole, timeout=5.0) if r.ok
        ]:
            assert time.monotonic() < deadline, sitl.log()[-2000:]
            time.sleep(0.3)

        def flood() -> None:
            while not stop.is_set():
                for r in session.get(keys.world_targets(fleet.name), payload=whole, timeout=10.0):
                    if r.ok is not None:
                        answered.append(len(r.ok.payload))

        threads = [threading.Thread(target=flood) for _ in range(2)]
        for t in threads:
            t.start()
        stamps: list[float] = []
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            got = c.pump(0.02)
            if any(m.get_type() == "GLOBAL_POSITION_INT" for m in got):
                stamps.append(time.monotonic())
            c.heartbeat()
        stop.set()
        for t in threads:
            t.join(20.0)
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        assert len(answered) >= 4, answered  # the flood was answered (each answer: every target)
        assert all(n > 200_000 * 32 for n in answered)
        # GLOBAL_POSITION_INT streams at 4 Hz: 20 in the 5 s, none of them late by a physics stall
        assert len(stamps) >= 18 and max(gaps) < 0.5, (len(stamps), max(gaps, default=None))
    finally:
        stop.set()
        c.close()
        session.close()
        assert sitl.stop() == 0, sitl.log()[-2000:]
        router.stop()
