"""The flight recorder on real MCAP files: round trip, schemas, throttling, threads, crash safety."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from pymavlink.dialects.v20 import ardupilotmega as mav
from support import REPO, write_fleet

from covernet.simulate import simulate
from fleet.codecs import AgentState, Coverage, Mission
from fleet.fleetfile import Fleet, load
from gcs import foxglove
from gcs.dryrunlog import record_dry_run
from gcs.logread import LogScan
from gcs.offline import make_plan
from gcs.recorder import FLEET_METADATA, FlightRecorder, dry_run_mission, plan_message

SCHEMA_DIR = REPO / "gcs" / "schemas"


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Fleet:
    """A 9-agent fleet (one layer)."""
    return load(write_fleet(tmp_path_factory.mktemp("fleet") / "fleet.toml", 24000, layers=1))


def packed(msg, system_id: int = 3, seq_link: mav.MAVLink | None = None):
    """A message as a receiver sees it: packed by a sender and parsed back."""
    sender = seq_link or mav.MAVLink(None, system_id, 1)
    return mav.MAVLink(None, 255, 190).parse_buffer(msg.pack(sender))[0]


def some_mavlink() -> list:
    """Messages of several shapes: integers, floats with NaN, arrays, text."""
    link = mav.MAVLink(None, 3, 1)
    return [
        packed(mav.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3), seq_link=link),
        packed(
            mav.MAVLink_global_position_int_message(
                1000, -353632610, 1491652300, 594000, 10000, 5, -3, 0, 900
            ),
            seq_link=link,
        ),
        packed(mav.MAVLink_attitude_message(1000, 0.1, float("nan"), 1.5, 0.0, 0.0, 0.0), seq_link=link),
        packed(
            mav.MAVLink_battery_status_message(
                0, 0, 0, 100, [3700] * 10, -1, -1, -1, 50, 0, 0, [0] * 4, 0, 0
            ),
            seq_link=link,
        ),
        packed(mav.MAVLink_statustext_message(6, b"PreArm: ok", 0, 0), seq_link=link),
        packed(mav.MAVLink_param_value_message(b"FS_GCS_ENABLE", 1.0, 9, 100, 3), seq_link=link),
    ]


def write_everything(path: Path, fleet: Fleet) -> dict:
    """A log with every record type; returns what was written."""
    targets = fleet.targets()
    plan, _ = make_plan(fleet, targets)
    mission = dry_run_mission(fleet, phase="standby")
    n = fleet.network.n_agents
    states = [
        AgentState(a, 1, 1.5, 1.7e9, (a * 1.0, -2.0, 10.0), (0.1, 0.2, -0.3), "active")
        for a in range(1, n + 1)
    ]
    first = fleet.network.first_follower
    cov = Coverage(
        first,
        1.5,
        {j: 1 / 3 for j in fleet.network.neighbours_of(first)},
        12,
        "ok",
        (1.0, 2.0, 10.0),
        "active",
        3.2,
    )
    rx = some_mavlink()
    tx = mav.MAVLink_command_long_message(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    with FlightRecorder(path, fleet, source="live") as rec:
        rec.mission(0, mission)
        rec.plan(0, plan, targets)
        rec.mission(1_000_000_000, mission.with_phase("coverage"))
        for s in states:
            rec.agent_state(1_500_000_000, s)
        rec.coverage(1_500_000_000, cov)
        for m in rx:
            rec.mavlink(1_600_000_000, 3, m)
        rec.mavlink(1_700_000_000, 3, tx, direction="tx")
        rec.event(2_000_000_000, "failsafe", "agent 3: link lost")
        pos = np.array([[s.pos_m[0], s.pos_m[1], s.pos_m[2]] for s in states])
        sp = pos + 0.5
        sp[0] = math.nan
        rec.fleet_snapshot(2_000_000_000, pos, sp)
    return {
        "mission": mission,
        "plan": plan,
        "targets": targets,
        "states": states,
        "cov": cov,
        "rx": rx,
        "tx": tx,
    }


def read_all(path: Path) -> list[tuple[str, str, int, dict]]:
    """(topic, schema name, log time, decoded JSON) by mcap's own seeking reader."""
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.append((channel.topic, schema.name, message.log_time, json.loads(message.data)))
    return out


def test_round_trip_of_every_record(tmp_path: Path, small: Fleet) -> None:
    path = tmp_path / "all.mcap"
    w = write_everything(path, small)
    msgs = read_all(path)
    by_topic: dict[str, list] = {}
    for topic, _, t, doc in msgs:
        by_topic.setdefault(topic, []).append((t, doc))
    missions = [Mission.decode(json.dumps(d).encode()) for _, d in by_topic["/mission"]]
    assert missions == [w["mission"], w["mission"].with_phase("coverage")]
    got_states = [AgentState.decode(json.dumps(d).encode()) for _, d in by_topic["/agents/state"]]
    assert got_states == [AgentState.decode(s.encode()) for s in w["states"]]
    assert {t for t, _ in by_topic["/agents/state"]} == {1_500_000_000}
    ((_, doc),) = by_topic["/agents/coverage"]
    assert Coverage.decode(json.dumps(doc).encode()) == Coverage.decode(w["cov"].encode())
    ((_, plan_doc),) = by_topic["/ground_truth/plan"]
    assert plan_doc == json.loads(plan_message(w["plan"]).encode())
    assert plan_doc["known_to_agents"] is False
    ((_, tg),) = by_topic["/ground_truth/targets"]
    assert tg["known_to_agents"] is False and tg["count"] == len(w["targets"])
    got = np.array([[r["x"], r["y"], r["z"], r["intensity"]] for r in tg["targets"]])
    np.testing.assert_array_equal(got[:, :3], w["targets"].positions)
    np.testing.assert_array_equal(got[:, 3], w["targets"].intensity)
    for m in w["rx"]:
        ((_, doc),) = by_topic[f"/mavlink/rx/{m.get_type()}"]
        expect = m.to_dict()
        expect.pop("mavpackettype")
        expect = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in expect.items()}
        assert doc["fields"] == expect
        assert (doc["agent_id"], doc["system_id"], doc["component_id"], doc["seq"]) == (
            3,
            m.get_srcSystem(),
            m.get_srcComponent(),
            m.get_seq(),
        )
    ((_, doc),) = by_topic["/mavlink/tx/COMMAND_LONG"]
    assert doc["fields"]["command"] == 400
    events = [d for _, d in by_topic["/events"]]
    assert events == [
        {"kind": "coverage-start", "text": "mission version 1 in phase coverage"},
        {"kind": "failsafe", "text": "agent 3: link lost"},
    ]
    assert [d["level"] for _, d in by_topic["/log"]] == [foxglove.LOG_INFO, foxglove.LOG_WARNING]
    ((_, scene),) = by_topic["/scene/fleet"]
    entities = {e["id"]: e for e in scene["entities"]}
    n = small.network.n_agents
    assert len(entities["vehicles"]["spheres"]) == len(small.network.in_neighbours)
    assert len(entities["vehicles"]["cubes"]) == small.network.n_boundary + 1
    assert len(entities["setpoints"]["lines"][0]["points"]) == 2 * (n - 1)  # the NaN setpoint is left out
    assert len(entities["zones"]["lines"][0]["indices"]) == 2 * 3 * len(small.network.in_neighbours)
    ((_, tf),) = by_topic["/tf"]
    assert [x["child_frame_id"] for x in tf["transforms"]] == [f"agent_{a}" for a in range(1, n + 1)]
    assert {x["parent_frame_id"] for x in tf["transforms"]} == {"map"}
    ((_, fix),) = by_topic["/location/2"]
    home = small.world.home
    assert fix["latitude"] == pytest.approx(home.latitude_deg + math.degrees(-2.0 / 6_378_137.0), abs=1e-9)
    assert fix["altitude"] == pytest.approx(home.altitude_m + 10.0)
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
    fm = meta[FLEET_METADATA]
    assert fm["fleet"] == "test" and fm["source"] == "live" and fm["fleet_file"] == "fleet.toml"
    table = json.loads(fm["network"])
    assert [
        a["in_neighbours"] for a in table if a["role"] == "follower"
    ] == small.network.in_neighbours.tolist()
    assert json.loads(fm["mission"])["layers"] == 1
    assert attachments[0].name == "fleet.toml" and attachments[0].data == small.path.read_bytes()


def test_every_channel_has_a_schema_and_every_message_validates(tmp_path: Path, small: Fleet) -> None:
    live = tmp_path / "live.mcap"
    write_everything(live, small)
    dry = tmp_path / "dry.mcap"
    targets = small.targets()
    plan, _ = make_plan(small, targets)
    m = small.mission
    flight = simulate(
        small.network,
        targets,
        m.leader_gains,
        small.spawn_positions(),
        duration_s=2.0,
        follower_gains=m.follower_gains,
    )
    record_dry_run(dry, small, plan, targets, flight)
    vendored = {p.stem: p.read_bytes() for p in (SCHEMA_DIR / "foxglove").glob("*.json")}
    for path in (live, dry):
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        names = {s.name for s in summary.schemas.values()}
        assert {
            "foxglove.SceneUpdate",
            "foxglove.FrameTransforms",
            "foxglove.LocationFix",
            "foxglove.Log",
        } <= names
        for ch in summary.channels.values():
            assert ch.schema_id != 0, ch.topic
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            assert schema.name.split(".")[0] in ("foxglove", "covernet", "mavlink")
            if schema.name.startswith("foxglove."):
                assert schema.data == vendored[schema.name.split(".")[1]]
                assert json.loads(schema.data)["title"] == schema.name
        validators: dict[int, jsonschema.protocols.Validator] = {}
        count = 0
        with open(path, "rb") as f:
            for schema, _channel, message in make_reader(f).iter_messages():
                v = validators.get(schema.id)
                if v is None:
                    doc = json.loads(schema.data)
                    jsonschema.validators.validator_for(doc).check_schema(doc)
                    v = validators[schema.id] = jsonschema.validators.validator_for(doc)(doc)
                v.validate(json.loads(message.data))
                count += 1
        assert count == summary.statistics.message_count > 0


def test_snapshots_are_throttled_on_log_time(tmp_path: Path, small: Fleet) -> None:
    path = tmp_path / "t.mcap"
    n = small.network.n_agents
    with FlightRecorder(path, small, source="simulate") as rec:
        for k in range(201):  # 2 s at 100 Hz
            rec.fleet_snapshot(k * 10_000_000, np.full((n, 3), float(k)), None)
        rec.fleet_snapshot(0, np.zeros((n, 3)), None)  # a clock that restarts is not throttled out
    topics = [t for t, *_ in read_all(path)]
    assert topics.count("/scene/fleet") == 22 and topics.count("/tf") == 22
    assert topics.count("/location/1") == 6


def test_threads_write_concurrently(tmp_path: Path, small: Fleet) -> None:
    path = tmp_path / "threads.mcap"
    n = small.network.n_agents

    def writer(agent: int) -> None:
        for k in range(500):
            rec.agent_state(
                k * 1_000_000, AgentState(agent, 1, k / 1e3, 0.0, (k, 0.0, 0.0), (0.0, 0.0, 0.0), "active")
            )

    with FlightRecorder(path, small, source="live", chunk_size=4096, flush_interval_s=0.01) as rec:
        threads = [threading.Thread(target=writer, args=(a,)) for a in range(1, n + 1)]
        for t in threads:
            t.start()
        for k in range(50):
            rec.fleet_snapshot(k * 100_000_000, np.zeros((n, 3)), None)
            rec.event(k, "tick", "x")
        for t in threads:
            t.join()
        stats = rec.stats()
    assert stats["dropped"] == 0
    per_agent = {}
    for topic, _, _, doc in read_all(path):
        if topic == "/agents/state":
            per_agent.setdefault(doc["id"], []).append(doc["pos"][0])
    assert {a: len(v) for a, v in per_agent.items()} == dict.fromkeys(range(1, n + 1), 500)
    assert all(v == sorted(v) for v in per_agent.values())


def test_close_is_idempotent_and_later_records_are_counted_as_dropped(tmp_path: Path, small: Fleet) -> None:
    rec = FlightRecorder(tmp_path / "c.mcap", small, source="simulate")
    rec.event(0, "x", "y")
    rec.close()
    rec.close()
    rec.event(1, "x", "late")
    st = rec.stats()
    assert st["closed"] and st["dropped"] == 2 and st["messages"] == 2  # /events and /log each
    assert st["bytes"] == (tmp_path / "c.mcap").stat().st_size
    with pytest.raises(ValueError, match="source"):
        FlightRecorder(tmp_path / "d.mcap", small, source="replay")
    with pytest.raises(ValueError, match="direction"):
        FlightRecorder(tmp_path / "e.mcap", small, source="live").mavlink(0, 1, some_mavlink()[0], "up")


def test_the_timer_puts_messages_on_disk_while_recording(tmp_path: Path, small: Fleet) -> None:
    path = tmp_path / "open.mcap"
    with FlightRecorder(path, small, source="live", flush_interval_s=0.1) as rec:
        for k in range(20):
            rec.event(k * 1_000_000, "tick", str(k))
        deadline = time.monotonic() + 5.0
        while rec.stats()["timer_flushes"] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        scan = LogScan(path)
        events = [e for e in scan if e.topic == "/events"]
        assert len(events) == 20 and not scan.complete and scan.truncation is not None


CHILD = """
import sys, time
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav
from fleet.codecs import AgentState
from fleet.fleetfile import load
from gcs.recorder import FlightRecorder, dry_run_mission

fleet = load(sys.argv[2])
n = fleet.network.n_agents
link = mav.MAVLink(None, 1, 1)
rec = FlightRecorder(sys.argv[1], fleet, source="live")
start = time.monotonic_ns()
rec.mission(0, dry_run_mission(fleet))
print("recording", flush=True)
k = 0
while True:  # 50 Hz: every agent's state and a MAVLink message, and a fleet snapshot
    t = time.monotonic_ns() - start
    pos = np.full((n, 3), k * 0.01)
    for i in range(n):
        rec.agent_state(t, AgentState(i + 1, 1, t / 1e9, time.time(), tuple(pos[i]), (0.0, 0.0, 0.0), "active"))
        m = mav.MAVLink_global_position_int_message(k, 1, 2, 3, 4, 0, 0, 0, 0)
        m.pack(link)
        rec.mavlink(t, i + 1, m)
    rec.fleet_snapshot(t, pos, None)
    k += 1
    time.sleep(0.02)
"""


@pytest.mark.slow
def test_a_sigkilled_recorder_loses_at_most_about_a_second(tmp_path: Path, small: Fleet) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(small.path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "recording", proc.stderr.read()
        started = time.monotonic()
        time.sleep(3.5)
        elapsed_s = time.monotonic() - started  # log time at the kill is at least this
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()
    with open(path, "rb") as f, pytest.raises(Exception):  # noqa: B017 - the reader fails as it likes
        make_reader(f).get_summary()
    linear = 0
    with open(path, "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                linear += 1
        except Exception:
            pass
    gcs = [sys.executable, "-m", "gcs", "log"]
    out = subprocess.run(
        [*gcs, "summary", str(path), "--json"], capture_output=True, text=True, cwd=REPO, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "ends without its summary" in out.stderr and "read up to log time" in out.stderr
    doc = json.loads(out.stdout)
    assert doc["complete"] is False and doc["log"]["messages"] == linear > 0
    assert elapsed_s - 1.3 <= doc["log"]["end_s"] <= elapsed_s + 1.0
    fixed = tmp_path / "killed.repaired.mcap"
    rep = subprocess.run([*gcs, "repair", str(path)], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert rep.returncode == 0, rep.stderr
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == linear
        assert sum(1 for _ in reader.iter_messages()) == linear
        assert "covernet.repair" in {m.name for m in reader.iter_metadata()}
    assert path.stat().st_size > 0  # the input is kept
