"""Bad input on purpose: 10^5 random and mutated MAVLink packets to a vehicle, to a bridge and
to the gcs, and malformed or hostile Zenoh payloads to the bridges and the gcs of a flying
fleet. Nothing crashes, valid traffic keeps flowing, every rejection is counted (and the
bridges' and the gcs's counts are visible in ``gcs status``)."""

from __future__ import annotations

import json
import math
import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support import M, MavClient, Process, free_tcp_port, free_udp_base, write_fleet

from fleet import keys
from fleet.fleetfile import load
from fleet.mavlink import MavLink
from fleet.zsession import open_client

PACKETS = 100_000


def _templates(target: int) -> list[bytes]:
    """Valid packets a ground station would send the vehicle (before mutation; appending junk
    leaves one valid, so none of them may change what the test checks: no arming here)."""
    gcs = MavLink(255, 190)
    msgs = [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        M.MAVLink_command_long_message(target, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(
            0, target, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, 5, 5, -10, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        M.MAVLink_param_request_read_message(target, 1, b"GUID_TIMEOUT", -1),
        M.MAVLink_request_data_stream_message(target, 1, 0, 10, 1),
        M.MAVLink_set_mode_message(target, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4),
    ]
    return [gcs.pack(m) for m in msgs]


def _hostile(target: int) -> list[bytes]:
    """Valid CRC, but values no vehicle may obey: NaN and absurd setpoints, unknown modes,
    a takeoff to a NaN or absurd altitude, messages for another system."""
    gcs = MavLink(255, 190)
    nan = math.nan
    msgs = [
        M.MAVLink_set_position_target_local_ned_message(
            0, target, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, nan, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        M.MAVLink_set_position_target_local_ned_message(
            0, target, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, 1e9, -1e9, -1e7, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        M.MAVLink_command_long_message(target, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 999, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(target, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, nan),
        M.MAVLink_command_long_message(target, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1e7),
        M.MAVLink_command_long_message(target, 1, 60000, 0, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(99, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_set_mode_message(99, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9),
    ]
    return [gcs.pack(m) for m in msgs]


def fuzz_packets(count: int, target: int, seed: int = 1) -> Iterator[bytes]:
    """``count`` datagrams: random bytes, mutated valid packets (bit flips, truncations,
    junk appended, a valid header over garbage) and valid-CRC hostile messages."""
    rng = np.random.default_rng(seed)
    templates, hostile = _templates(target), _hostile(target)
    for _ in range(count):
        kind = rng.integers(0, 10)
        if kind < 3:
            yield rng.bytes(int(rng.integers(0, 300)))
            continue
        if kind < 5:
            yield hostile[int(rng.integers(len(hostile)))]
            continue
        pkt = bytearray(templates[int(rng.integers(len(templates)))])
        how = rng.integers(0, 4)
        if how == 0:
            for _ in range(int(rng.integers(1, 5))):
                pkt[int(rng.integers(len(pkt)))] ^= 1 << int(rng.integers(8))
        elif how == 1:
            pkt = pkt[: int(rng.integers(1, len(pkt)))]
        elif how == 2:
            pkt += rng.bytes(int(rng.integers(1, 64)))
        else:
            pkt = pkt[:10] + bytearray(rng.bytes(int(rng.integers(0, 255))))
        yield bytes(pkt)


def _blast(port: int, packets: Iterator[bytes], keepalive=None) -> int:
    """Send every packet to ``port`` on loopback, a little at a time; returns how many."""
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for pkt in packets:
            s.sendto(pkt, ("127.0.0.1", port))
            sent += 1
            if sent % 500 == 0:
                time.sleep(0.004)  # what a loopback socket buffer holds; a flood only fills it
                if keepalive is not None:
                    keepalive()
    return sent


@pytest.mark.slow
def test_a_vehicle_survives_1e5_random_mutated_and_hostile_packets(tmp_path: Path) -> None:
    fleet_path = write_fleet(tmp_path / "fleet.toml", free_udp_base(9), layers=1, name="fz")
    port = load(fleet_path).vehicle(1).port
    stats = tmp_path / "sitl.json"
    sitl = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet_path), "--no-world", "--stats-json", str(stats)],
        tmp_path / "sitl.log",
    )
    good = MavClient(port)
    try:
        good.connect()
        assert good.set_mode(4).result == M.MAV_RESULT_ACCEPTED
        before = good.now("LOCAL_POSITION_NED")

        def keepalive() -> None:
            good.heartbeat()
            good.pump(0.0)

        sent = _blast(port, fuzz_packets(PACKETS, 1), keepalive)
        assert sitl.alive(), sitl.log()[-3000:]
        hb = good.now("HEARTBEAT", timeout_s=5.0)
        assert hb is not None and hb.custom_mode == 4 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        after = good.now("LOCAL_POSITION_NED")
        assert after is not None and after.time_boot_ms > before.time_boot_ms
        assert abs(after.z) < 0.1  # no hostile setpoint or takeoff was obeyed: still on the ground
        assert good.set_mode(5).result == M.MAV_RESULT_ACCEPTED  # commands still work
    finally:
        good.close()
        assert sitl.stop() == 0
    doc = json.loads(stats.read_text())
    rejected = doc["dropped"] + doc["refused"] + doc["foreign"]
    print(
        f"\nvehicle fuzz: sent {sent}, rejected {rejected} (dropped {doc['dropped']}, refused {doc['refused']}, "
        f"for other systems {doc['foreign']}), crashes 0"
    )
    assert sent == PACKETS
    assert rejected > PACKETS // 4


def _hostile_payloads(fleet: str) -> dict[str, list[bytes]]:
    """Key -> payloads that no process of the fleet may take (or crash on)."""
    state = {
        "id": 5,
        "v": 1,
        "t": 1.0,
        "wall": time.time(),
        "pos": [0, 0, 10],
        "vel": [0, 0, 0],
        "status": "active",
    }

    def variant(**change) -> bytes:
        return json.dumps({**state, **change}).encode()

    junk = [b"", b"\x00\xff\xfe", b"not json", b"[]", b"{}", b"[" * 50_000, b"9" * 2_000_000, b'{"id": 5']
    states = [
        *junk,
        variant(id=999),  # another agent's id on agent 5's key
        variant(id="5"),
        variant(pos=[math.nan, 0, 10]),
        variant(pos=[1e300, 0, 10]),
        variant(pos=[1, 2]),
        variant(pos="north"),
        variant(vel=[0, 0, "x"]),
        variant(status=["active"]),
        variant(status="x" * 1000),
        variant(v=True),
        variant(rej=-1),
    ]
    mission = [
        *junk,
        json.dumps({"format": "covernet.mission/1", "fleet": fleet, "version": -1}).encode(),
        json.dumps(
            {"format": "covernet.mission/1", "fleet": fleet, "version": 99, "phase": "explode"}
        ).encode(),
        json.dumps(
            {
                "format": "covernet.mission/1",
                "fleet": fleet,
                "version": 99,
                "phase": "coverage",
                "dim": 2,
                "altitude_m": 10,
                "epsilon": 0.001,
                "setpoint_rate_hz": 20,
                "time_scale": 1,
                "sensor_margin_m": 5,
                "stale_after_s": 0.5,
                "agents": {"6": {"role": "follower", "in_neighbours": [1, 2, 77]}},
            }
        ).encode(),
    ]
    coverage = [
        *junk,
        json.dumps({"id": 6, "t": 1, "weights": {"1": math.inf}, "setpoint": [0, 0, 10]}).encode(),
        json.dumps({"id": 6, "t": 1, "weights": {"x": 1}, "setpoint": [0, 0, 10]}).encode(),
        json.dumps({"id": 6, "t": 1, "weights": {}, "setpoint": [0, 0], "sent": -5}).encode(),
    ]
    nearby = [
        *junk,
        json.dumps({"id": 6, "t": 1, "vehicles": [[0, 0, 10, 0, 0]]}).encode(),
        json.dumps({"id": 7, "t": 1, "vehicles": []}).encode(),  # agent 7's reading on 6's key
        json.dumps({"id": 6, "t": 1, "vehicles": [[math.nan] * 6]}).encode(),
        json.dumps({"id": 6, "t": 1, "vehicles": [[0] * 6] * 10_000}).encode(),
    ]
    return {
        keys.agent_state(fleet, 5): states,
        keys.mission(fleet): mission,
        keys.agent_coverage(fleet, 6): coverage,
        keys.world_nearby(fleet, 6): nearby,
    }


@pytest.mark.slow
def test_a_flying_fleet_shrugs_off_hostile_payloads_and_mavlink_garbage(tmp_path: Path) -> None:
    path = write_fleet(
        tmp_path / "fleet.toml", free_udp_base(9), layers=1, name="fz", router_port=free_tcp_port()
    )
    fleet = load(path)
    procs = [
        Process(["-m", "gcs", "router", "--fleet", str(path)], tmp_path / "router.log"),
        Process(["-m", "sitl.cli", "--fleet", str(path)], tmp_path / "sitl.log"),
        Process(["-m", "agent_bridge", "--fleet", str(path), "--ids", "1-9"], tmp_path / "bridges.log"),
        Process(["-m", "gcs", "run", "--fleet", str(path)], tmp_path / "gcs.log"),
    ]
    session = open_client(fleet.zenoh.router, None, 30.0)

    def status() -> dict | None:
        replies = [r for r in session.get(keys.gcs_status(fleet.name), timeout=3.0) if r.ok is not None]
        return json.loads(replies[0].ok.payload.to_bytes()) if replies else None

    def wait(predicate, timeout_s: float) -> dict:
        end, last = time.monotonic() + timeout_s, None
        while time.monotonic() < end:
            last = status()
            if last is not None and predicate(last):
                return last
            assert all(p.alive() for p in procs), [p.log()[-1500:] for p in procs if not p.alive()]
            time.sleep(0.5)
        raise AssertionError(f"timed out; last status {json.dumps(last)[-2000:]}")

    def healthy(s: dict) -> bool:
        return all(
            r["bridge"] == "active" and r["to_plan_m"] is not None and r["to_plan_m"] < 0.5
            for r in s["agents"]
        )

    try:
        wait(lambda s: s["converged_s"] is not None, 120.0)
        # Zenoh: every hostile payload, many times over, while the fleet flies
        counts = {}
        for key, payloads in _hostile_payloads(fleet.name).items():
            for _ in range(30):
                for p in payloads:
                    session.put(key, p)
            counts[key] = 30 * len(payloads)
        for verb, payload in (
            ("explode", b""),
            ("update", b"\x00 not toml"),
            ("update", b"[fleet]\nname = 1"),
        ):
            replies = list(
                session.get(f"{keys.fleet_root(fleet.name)}/cmd/{verb}", payload=payload, timeout=6.0)
            )
            answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
            assert answers and not answers[0]["ok"] and answers[0]["error"], (verb, answers)
        # MAVLink: garbage to every client of vehicle 7 (its bridge and the gcs); from another
        # address than the vehicle's it is dropped unparsed and counted (the parser's own
        # robustness is tests/test_mavlink.py's and the vehicle fuzz's)
        ports = sorted(
            {int(p) for p in re.findall(r"vehicle 7: new client 127\.0\.0\.1:(\d+)", procs[1].log())}
        )
        assert len(ports) >= 2, procs[1].log()[-2000:]
        sent = sum(_blast(p, fuzz_packets(PACKETS // 2, 7, seed=p)) for p in ports)
        s = wait(healthy, 30.0)
        assert s["stage"] == "flying" and s["phase"] == "coverage" and s["mission_version"] == 1
        gcs_rejected = s["rejected_payloads"]
        bridge_rejected = max(r["bridge_rejected"] or 0 for r in s["agents"])
        link_rejected = next(r["link_rejected"] for r in s["agents"] if r["id"] == 7)
        assert gcs_rejected > 0 and bridge_rejected > 0 and link_rejected > 0
        print(
            f"\nfleet fuzz: {sum(counts.values())} hostile Zenoh payloads and {sent} MAVLink datagrams sent; "
            f"gcs rejected {gcs_rejected} payloads and {link_rejected} foreign datagrams on vehicle 7's link, "
            f"the bridges' process {bridge_rejected} inputs; crashes 0"
        )
    finally:
        session.close()
        procs[3].kill()  # the gcs: the test is over, it is not given the fleet's landing to wait for
        for p in reversed(procs):
            p.stop(timeout_s=60.0)
