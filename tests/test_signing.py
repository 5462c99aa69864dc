"""MAVLink 2 signing on the vehicle links: the key from a secret file named by the fleet file;
unsigned, wrongly signed and replayed packets refused and counted by a real sitl over UDP."""

from __future__ import annotations

import json
import secrets
import time
from pathlib import Path

import pytest
from support import M, MavClient, Process, free_tcp_port, free_udp_base, write_fleet

from fleet.errors import FleetFileError
from fleet.fleetfile import load
from fleet.mavlink import MavLink

GUIDED, LOITER = 4, 5


def _signed_fleet(tmp_path: Path, key: bytes) -> Path:
    base = free_udp_base(9)
    path = write_fleet(tmp_path / "fleet.toml", base, layers=1, name="signed", router_port=free_tcp_port())
    (tmp_path / "fleet.key").write_text(key.hex() + "\n")
    text = path.read_text().replace(
        f"mavlink_base_port = {base}", f'mavlink_base_port = {base}\nsigning_key_file = "fleet.key"'
    )
    path.write_text(text)
    return path


def _client(port: int, key: bytes | None) -> MavClient:
    c = MavClient(port)
    c.link = MavLink(255, 190, key)
    return c


def test_the_key_is_read_from_its_file_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    key = secrets.token_bytes(32)
    fleet = load(_signed_fleet(tmp_path, key))
    assert fleet.signing_key == key
    assert key.hex() not in (tmp_path / "fleet.toml").read_text()
    (tmp_path / "fleet.key").write_text("not a key")
    with pytest.raises(FleetFileError, match=r"vehicles\.signing_key_file"):
        load(tmp_path / "fleet.toml")


@pytest.mark.slow
def test_a_signed_vehicle_obeys_only_signed_fresh_commands(tmp_path: Path) -> None:
    key = secrets.token_bytes(32)
    fleet_path = _signed_fleet(tmp_path, key)
    port = load(fleet_path).vehicle(1).port
    stats = tmp_path / "sitl.json"
    sitl = Process(
        ["-m", "sitl.cli", "--fleet", str(fleet_path), "--no-world", "--stats-json", str(stats)],
        tmp_path / "sitl.log",
    )
    good = _client(port, key)
    unsigned = _client(port, None)
    wrong = _client(port, secrets.token_bytes(32))
    try:
        hb = good.connect()  # the vehicle's own heartbeat verifies with the key
        assert hb.get_srcSystem() == 1
        assert good.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED

        # unsigned and wrongly signed: no answer, no telemetry, no mode change
        for c in (unsigned, wrong):
            assert c.wait("HEARTBEAT", timeout_s=1.5) is None
            assert c.set_mode(LOITER) is None
        hb = good.now("HEARTBEAT")
        assert hb.custom_mode == GUIDED

        # a replayed signed packet (captured, sent again later) is refused
        captured = good.link.pack(
            M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)
        )
        good.send_raw(captured)
        assert good.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE, 3.0) is not None
        assert good.now("HEARTBEAT").custom_mode == LOITER
        assert good.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        good.send_raw(captured)  # the same bytes again
        time.sleep(0.5)
        assert all(good.now("HEARTBEAT").custom_mode == GUIDED for _ in range(3))
    finally:
        for c in (good, unsigned, wrong):
            c.close()
        assert sitl.stop() == 0
    doc = json.loads(stats.read_text())
    print("sitl counts:", {k: doc[k] for k in ("messages", "commands", "refused", "dropped")})
    assert doc["dropped"] >= 4  # every refused packet is counted


@pytest.mark.slow
def test_a_signed_fleet_flies_with_gcs_up(tmp_path: Path) -> None:
    """The gcs, every bridge and every vehicle sign with the fleet's key, end to end."""
    import subprocess
    import sys

    from support import REPO

    fleet_path = _signed_fleet(tmp_path, secrets.token_bytes(32))
    out = tmp_path / "up.json"
    with (tmp_path / "up.log").open("wb") as log:
        rc = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs",
                "up",
                "--fleet",
                str(fleet_path),
                "--until",
                "converged",
                "--json",
                str(out),
            ],
            cwd=REPO,
            stdout=log,
            stderr=subprocess.STDOUT,
            timeout=240,
        ).returncode
    assert rc == 0, (tmp_path / "up.log").read_text()[-3000:]
    doc = json.loads(out.read_text())
    assert doc["flight"]["converged_0p5_s"] <= 15.0
    assert doc["processes"]["sitl"]["dropped"] == 0  # nobody on the fleet sent an unsigned packet


def test_a_forged_datagram_does_not_lock_a_signed_client_out(tmp_path: Path) -> None:
    """One datagram without the key, on the client's own stream with timestamp 2**48 - 1: the
    sitl checks the HMAC before it touches the stream, so the client is still answered."""
    key = secrets.token_bytes(32)
    fleet_path = _signed_fleet(tmp_path, key)
    port = load(fleet_path).vehicle(1).port
    sitl = Process(["-m", "sitl.cli", "--fleet", str(fleet_path), "--no-world"], tmp_path / "sitl.log")
    good = _client(port, key)
    try:
        good.connect()
        assert good.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        forger = MavLink(255, 190, secrets.token_bytes(32))  # the client's ids and link id
        forger.mav.signing.timestamp = 2**48 - 2
        forged = forger.pack(
            M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)
        )
        good.send_raw(forged)  # from the client's own address, the worst case
        time.sleep(0.3)
        assert good.now("HEARTBEAT").custom_mode == GUIDED
        for mode in (LOITER, GUIDED):
            ack = good.set_mode(mode)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    finally:
        good.close()
        assert sitl.stop() == 0


def test_a_key_file_that_is_not_one_is_refused_at_once_and_an_open_one_warned_of(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    key = secrets.token_bytes(32)
    path = _signed_fleet(tmp_path, key)
    text = path.read_text()
    path.write_text(text.replace('signing_key_file = "fleet.key"', 'signing_key_file = "/dev/zero"'))
    with pytest.raises(FleetFileError, match=r"vehicles\.signing_key_file.*over 4096 bytes"):
        load(path)  # 4 kB of it read, not zeros until the memory runs out
    path.write_text(text)
    (tmp_path / "fleet.key").chmod(0o600)
    with caplog.at_level("WARNING", logger="fleet.fleetfile"):
        load(path)
    assert not caplog.records
    (tmp_path / "fleet.key").chmod(0o644)
    with caplog.at_level("WARNING", logger="fleet.fleetfile"):
        assert load(path).signing_key == key
    assert any("others than its owner can read" in r.getMessage() for r in caplog.records)


def test_unsigned_senders_never_take_a_signed_vehicle_s_client_places(tmp_path: Path) -> None:
    """Eight unsigned sockets sending heartbeats used to hold every client place of a vehicle:
    on a signed vehicle only a packet that carries the key takes a place, so a signed ground
    station that comes later is answered at once."""
    from sitl.server import MAX_CLIENTS

    key = secrets.token_bytes(32)
    fleet_path = _signed_fleet(tmp_path, key)
    port = load(fleet_path).vehicle(1).port
    sitl = Process(["-m", "sitl.cli", "--fleet", str(fleet_path), "--no-world"], tmp_path / "sitl.log")
    squatters = [_client(port, None) for _ in range(MAX_CLIENTS + 2)]
    good = _client(port, key)
    try:
        probe = _client(port, key)
        probe.connect()
        probe.close()
        for _ in range(3):
            for c in squatters:
                c.heartbeat()
            time.sleep(0.2)
        hb = good.connect(timeout_s=3.0)
        assert hb.get_srcSystem() == 1
        assert good.set_mode(GUIDED).result == M.MAV_RESULT_ACCEPTED
        assert all(c.wait("HEARTBEAT", timeout_s=0.2) is None for c in squatters)
    finally:
        for c in (*squatters, good):
            c.close()
        assert sitl.stop() == 0
    assert "too many clients" not in sitl.log()
