"""The live view (Foxglove WebSocket protocol) with a real client from outside
(:mod:`foxglove_client`, the ``websockets`` package): what the view serves is what the log holds,
the operator's services, replay with playback, a stuck viewer, and ``--foxglove``'s parsing.

The live fleet's view (``gcs up --foxglove``, services on a flying fleet, ``gcs log serve`` of
its log) is the one slow test at the end.
"""

from __future__ import annotations

import asyncio
import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from foxglove_client import Viewer, watch
from hypothesis import given
from hypothesis import strategies as st
from support import LIVE_FLIGHT, REPO, free_tcp_port, free_udp_base, write_fleet

from fleet.fleetfile import load
from gcs import foxglove as fx
from gcs.dryrunlog import record_dry_run
from gcs.liveview import (
    LATCHED_TOPICS,
    SERVICE_VERBS,
    STATUS_TOPIC,
    Endpoint,
    LiveView,
    LiveViewError,
    parse_endpoint,
)
from gcs.logread import LogScan
from gcs.logserve import LogPlayer, load_served
from gcs.mission import fly, plan_for

FOXGLOVE_SCHEMAS = {name: json.loads(fx.schema_bytes(name)) for name in fx.FOXGLOVE_SCHEMAS}


def _view(**kw) -> LiveView:
    return LiveView(Endpoint("127.0.0.1", 0), name="test", **kw)


@pytest.fixture(scope="module")
def small_fleet(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("fleet")
    return load(write_fleet(d / "fleet.toml", free_udp_base(9), layers=1))


@pytest.fixture(scope="module")
def dry_run(small_fleet):
    """A 3-s dry run of the 9-agent fleet: (fleet, plan, targets, flight)."""
    targets = small_fleet.targets(None)
    plan = plan_for(small_fleet, targets)
    return small_fleet, plan, targets, fly(small_fleet, targets, 3.0)


# ------------------------------------------------------------------------ --foxglove


@given(
    host=st.sampled_from(["127.0.0.1", "localhost", "0.0.0.0", "10.1.2.3", "drone-gs.local"]),
    port=st.integers(0, 65535),
)
def test_an_endpoint_is_read_back_as_written(host: str, port: int) -> None:
    assert parse_endpoint(f"{host}:{port}") == Endpoint(host, port)
    assert str(parse_endpoint(f"{host}:{port}")) == f"{host}:{port}"
    assert parse_endpoint(f"[::1]:{port}") == Endpoint("::1", port)
    assert parse_endpoint(f":{port}") == Endpoint("127.0.0.1", port)


@pytest.mark.parametrize(
    "text",
    [
        "",
        "8765",
        "127.0.0.1",
        "127.0.0.1:",
        "127.0.0.1:65536",
        "127.0.0.1:-1",
        "::1:8765",
        "[::1]8765",
        "h:8²",
    ],
)
def test_a_bad_endpoint_is_a_one_line_error(text: str) -> None:
    with pytest.raises(ValueError, match="--foxglove"):
        parse_endpoint(text)


def test_off_is_no_view_and_a_busy_port_is_an_error() -> None:
    assert parse_endpoint("off") is None and parse_endpoint("OFF") is None
    view = _view()
    try:
        with pytest.raises(LiveViewError, match=r"in use|bind"):
            LiveView(Endpoint("127.0.0.1", view.port), name="second")
    finally:
        view.close()


def test_the_cli_refuses_an_endpoint_it_cannot_parse() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "gcs", "up", "--foxglove", "nowhere"], cwd=REPO, capture_output=True, text=True
    )
    assert out.returncode == 2 and "HOST:PORT" in out.stderr and "Traceback" not in out.stderr


# --------------------------------------------------------------- one definition, two sinks


def test_the_viewer_gets_the_bytes_the_log_holds(tmp_path: Path, dry_run) -> None:
    fleet, plan, targets, flight = dry_run
    view = _view()
    got: dict = {}

    def viewer() -> None:
        got["r"] = watch(view.url, 6.0)

    t = threading.Thread(target=viewer)
    path = tmp_path / "dry.mcap"
    record_dry_run(tmp_path / "first.mcap", fleet, plan, targets, flight, live=view)  # advertises them all
    t.start()
    deadline = time.time() + 10
    while view.stats()["subscriptions"] < view.stats()["channels"] and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # the last subscription's callback runs before the server adds it
    try:
        record_dry_run(path, fleet, plan, targets, flight, live=view, speed=2.0)
    finally:
        t.join(20)
        view.close()
    seen = got["r"]
    in_file: dict[str, list[tuple[int, bytes]]] = {}
    for e in LogScan(path):
        in_file.setdefault(e.topic, []).append((e.log_time_ns, e.data))
    # every channel of the file, and every message of it, in order, with its log time
    for topic in ("/scene/fleet", "/tf", "/agents/state", "/agents/coverage", "/location/3", "/events"):
        assert seen.messages.get(topic) == in_file[topic], topic
    for topic in LATCHED_TOPICS:  # once at least (resent on subscription)
        assert seen.messages[topic][-1] == in_file[topic][-1], topic
    # the same schema, by name and bytes, on both
    adverts = {ch["topic"]: ch for ch in seen.channels.values()}
    scan = LogScan(path)
    list(scan)
    for ch in scan.channels.values():
        schema = scan.schemas[ch.schema_id]
        assert adverts[ch.topic]["schemaName"] == schema.name
        assert json.loads(adverts[ch.topic]["schema"]) == json.loads(schema.data)
    # Foxglove's own schemas accept the scene, the frames, the map's fixes and the log lines
    for topic, name in (
        ("/scene/fleet", fx.SCENE_UPDATE),
        ("/tf", fx.FRAME_TRANSFORMS),
        ("/location/1", fx.LOCATION_FIX),
        ("/log", fx.LOG),
    ):
        for doc in seen.decoded(topic)[:20]:
            jsonschema.validate(doc, FOXGLOVE_SCHEMAS[name])
    assert seen.times_ns and seen.times_ns[-1] == in_file["/scene/fleet"][-1][0]


def test_a_live_view_alone_encodes_only_what_a_viewer_watches(dry_run) -> None:
    fleet, plan, targets, flight = dry_run
    view = _view()
    try:
        record_dry_run(None, fleet, plan, targets, flight, live=view)
        # nobody subscribed: only the latched messages were kept, none sent
        assert view.sent == 0
        assert view.stats()["channels"] >= 11 + 9
    finally:
        view.close()


def test_a_stuck_viewer_never_blocks_the_writer() -> None:
    view = _view(backlog=64)
    view.advertise("/big", "test.Big", b'{"type":"object"}')
    payload = json.dumps({"x": "y" * 20_000}).encode()

    async def stuck(ready: threading.Event, release: threading.Event, seen: dict) -> None:
        v = Viewer(view.url)
        async with v:
            await v.pump(0.5)  # subscribes
            ready.set()
            while not release.is_set():  # reads nothing: the server's queue for it fills
                await asyncio.sleep(0.05)
            await v.pump(1.0)
            seen["count"] = v.got.count("/big")

    ready, release, seen = threading.Event(), threading.Event(), {}
    t = threading.Thread(target=lambda: asyncio.run(stuck(ready, release, seen)))
    t.start()
    assert ready.wait(10)
    written = 0
    done = threading.Event()

    def writer() -> None:
        nonlocal written
        for k in range(5000):
            view.write("/big", k, payload)
            written += 1
        done.set()

    w = threading.Thread(target=writer)
    w.start()
    finished = done.wait(60)
    release.set()
    t.join(30)
    view.close()
    assert finished, f"the writer was held up by a viewer that reads nothing ({written} of 5000 written)"
    # the viewer got at most its backlog plus what the socket buffers held: the rest was dropped
    print("stuck viewer got", seen.get("count"))
    assert seen.get("count", 0) < 1000


# ----------------------------------------------------------------------------- services


def test_the_operator_services_answer_and_refuse_with_the_reason() -> None:
    calls: list[str] = []

    def handler(verb: str) -> dict:
        calls.append(verb)
        if verb == "land":
            return {"ok": False, "error": "the fleet is on the ground"}
        return {"ok": True, "phase": verb}

    view = _view(services=True)
    view.serve_commands(handler)

    async def go():
        async with Viewer(view.url) as v:
            await v.pump(0.5)
            assert set(v.got.services) == set(SERVICE_VERBS)
            assert "services" in v.got.server_info["capabilities"]
            return [await v.call(verb, {}) for verb in ("hold", "land", "rtl")]

    try:
        answers = asyncio.run(go())
    finally:
        view.close()
    assert answers[0] == ("ok", {"ok": True, "phase": "hold"})
    assert answers[1][0] == "failed" and "on the ground" in answers[1][1]
    assert answers[2] == ("ok", {"ok": True, "phase": "rtl"})
    assert calls == ["hold", "land", "rtl"]


# -------------------------------------------------------------------------------- replay


@pytest.fixture(scope="module")
def dry_log(tmp_path_factory: pytest.TempPathFactory, dry_run) -> Path:
    path = tmp_path_factory.mktemp("log") / "dry.mcap"
    record_dry_run(path, *dry_run)
    return path


def test_a_served_log_plays_in_full_with_its_time_range(dry_log: Path) -> None:
    served = load_served(dry_log, progress=False)
    player = LogPlayer(served, speed=20.0)
    view = _view(playback_range_ns=served.range_ns, listener=player)
    stop = threading.Event()
    t = threading.Thread(target=player.run, args=(view, stop), kwargs={"once": True})
    t.start()
    try:
        seen = watch(view.url, 3.0)
    finally:
        stop.set()
        t.join(10)
        view.close()
    info = seen.server_info
    assert "playbackControl" in info["capabilities"]
    assert info["dataStartTime"] == {"sec": 0, "nsec": 0}
    end = served.range_ns[1]
    assert info["dataEndTime"] == {"sec": end // 1_000_000_000, "nsec": end % 1_000_000_000}
    counts: dict[str, int] = {}
    for topic in served.topics:
        counts[topic] = counts.get(topic, 0) + 1
    for topic, n in counts.items():
        if topic in LATCHED_TOPICS:
            assert seen.count(topic) >= n, topic
        else:
            assert seen.count(topic) == n, topic
    assert player.times_played_through == 1
    assert seen.times_ns[-1] == end


class _Request:
    def __init__(self, command, speed: float, seek: int | None) -> None:
        self.playback_command, self.playback_speed, self.seek_time, self.request_id = (
            command,
            speed,
            seek,
            "r1",
        )


def test_seeking_answers_with_the_new_time_and_sends_the_latched_messages_again(dry_log: Path) -> None:
    from foxglove.websocket import PlaybackCommand, PlaybackStatus

    served = load_served(dry_log, progress=False)
    player = LogPlayer(served, speed=1.0)
    lo, hi = served.range_ns
    middle = (lo + hi) // 2
    state = player.on_playback_control_request(_Request(PlaybackCommand.Pause, 2.0, middle))
    assert state.current_time == middle and state.did_seek and state.request_id == "r1"
    assert state.status == PlaybackStatus.Paused and state.playback_speed == 2.0
    state = player.on_playback_control_request(_Request(PlaybackCommand.Play, 2.0, hi + 10**12))
    assert state.current_time == hi and state.status == PlaybackStatus.Playing  # clamped to the range
    with pytest.raises(ValueError):
        LogPlayer(served, speed=0.0)


def test_log_serve_refuses_a_missing_file_and_a_busy_port(tmp_path: Path, dry_log: Path) -> None:
    missing = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "log",
            "serve",
            str(tmp_path / "nope.mcap"),
            "--foxglove",
            "127.0.0.1:0",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 2 and "no such file" in missing.stderr and "Traceback" not in missing.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run(
            [sys.executable, "-m", "gcs", "log", "serve", str(dry_log), "--foxglove", f"127.0.0.1:{port}"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert out.returncode == 1 and "cannot serve" in out.stderr and "Traceback" not in out.stderr


# ---------------------------------------------------------------------- the live fleet


def _wait_for_line(log: Path, pattern: str, proc: subprocess.Popen, timeout_s: float) -> re.Match:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        m = re.search(pattern, log.read_text(errors="replace"))
        if m:
            return m
        assert proc.poll() is None, log.read_text()[-3000:]
        time.sleep(0.2)
    raise AssertionError(f"no {pattern!r} in {log}: {log.read_text()[-2000:]}")


@pytest.mark.slow
@LIVE_FLIGHT
def test_gcs_up_serves_the_flight_live_obeys_services_and_its_log_replays(tmp_path: Path) -> None:
    fleet_path = write_fleet(tmp_path / "fleet.toml", free_udp_base(9), layers=1, router_port=free_tcp_port())
    port = free_tcp_port()
    record = tmp_path / "flight.mcap"
    log = tmp_path / "up.log"
    cmd = ["-m", "gcs", "up", "--fleet", str(fleet_path), "--until", "15", "--foxglove", f"127.0.0.1:{port}"]
    cmd += ["--record", str(record), "--json", str(tmp_path / "up.json")]
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, *cmd], cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    try:
        url = _wait_for_line(log, r"live view on (ws://\S+)", proc, 60).group(1)
        assert url == f"ws://127.0.0.1:{port}"

        async def fly_and_steer():
            async with Viewer(url) as v:
                for _ in range(180):  # until coverage flies
                    await v.pump(1.0)
                    status = v.got.decoded(STATUS_TOPIC)
                    if status and status[-1]["phase"] == "coverage" and status[-1]["stage"] == "flying":
                        break
                hold = await v.call("hold", {})
                await v.pump(2.0)
                held = v.got.decoded(STATUS_TOPIC)[-1]["phase"]
                resume = await v.call("resume", {})
                await v.pump(2.0)
                return v.got, hold, held, resume

        got, hold, held, resume = asyncio.run(fly_and_steer())
        assert proc.wait(240) == 0, log.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(60)
    # the console: one line per bring-up stage, none per vehicle, and the summary's tables
    text = log.read_text()
    assert re.search(r"stage: arm: 9/9 in [0-9.]+ s", text) and re.search(r"takeoff: 9/9 at 10 m in", text)
    assert "vehicle: 1: mode" not in text
    assert re.search(r"process\s+count\s+CPU s", text) and re.search(r"\n  setpoints\s+median", text)
    assert hold == ("ok", {"ok": True, "phase": "hold"}) and held == "hold"
    assert resume == ("ok", {"ok": True, "phase": "coverage"})
    scenes = got.decoded("/scene/fleet")
    assert len(scenes) > 20 and got.count("/tf") > 20 and got.count("/mavlink/rx/HEARTBEAT") > 9
    for doc in scenes[-5:]:
        jsonschema.validate(doc, FOXGLOVE_SCHEMAS[fx.SCENE_UPDATE])
    frames = {t["child_frame_id"] for t in got.decoded("/tf")[-1]["transforms"]}
    assert frames == {f"agent_{a}" for a in range(1, 10)}
    status = got.decoded(STATUS_TOPIC)[-1]
    assert len(status["agents"]) == 9 and status["fleet"] == "test"
    # the operator's commands went through the ground station: its events and log say so
    assert any("hold" in e["text"] or "hold" in e["kind"] for e in got.decoded("/events"))

    # the recorded flight, served back
    serve_log = tmp_path / "serve.log"
    serve_args = ["--speed", "20", "--once"]
    port2 = free_tcp_port()
    with serve_log.open("wb") as out:
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs",
                "log",
                "serve",
                str(record),
                "--foxglove",
                f"127.0.0.1:{port2}",
                *serve_args,
            ],
            cwd=REPO,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        _wait_for_line(serve_log, r"live view on ws://", server, 60)
        replay = watch(f"ws://127.0.0.1:{port2}", 8.0)
        assert server.wait(60) == 0, serve_log.read_text()[-2000:]
    finally:
        if server.poll() is None:
            server.terminate()
            server.wait(30)
    in_file: dict[str, int] = {}
    for e in LogScan(record):
        in_file[e.topic] = in_file.get(e.topic, 0) + 1
    assert replay.count("/scene/fleet") == in_file["/scene/fleet"]
    assert replay.count("/agents/state") == in_file["/agents/state"]
    assert replay.count("/mavlink/rx/LOCAL_POSITION_NED") == in_file["/mavlink/rx/LOCAL_POSITION_NED"]
    assert "played through 1 time" in serve_log.read_text()


# -------------------------------------------------------------------------------- layout


def _panels(node: dict) -> list[dict]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]


def test_the_shipped_layout_is_the_default_mission_s_and_reads_channels_the_log_has(tmp_path: Path) -> None:
    from gcs.foxglovelayout import layout_json

    fleet = load(REPO / "deploy" / "fleet.toml")
    text = layout_json(fleet)
    assert (REPO / "deploy" / "foxglove-layout.json").read_text() == text, (
        "run: gcs layout --out deploy/foxglove-layout.json"
    )
    doc = json.loads(text)
    panels = {p["panelType"]: p for p in _panels(doc["content"])}
    assert {"ThreeDee", "Map", "Plot", "Log", "ServiceCall"} <= set(panels)
    assert panels["Log"]["config"]["topicToRender"] == "/log"
    paths = [
        s["value"] for p in _panels(doc["content"]) if p["panelType"] == "Plot" for s in p["config"]["paths"]
    ]
    assert "/fleet/tracking.agents[:].error_m" in paths
    weight_paths = [p for p in paths if ".weights[" in p or ".desired_weights[" in p]
    assert len(weight_paths) == 2 * len(fleet.network.neighbours_of(41))
    assert all(p.startswith("/fleet/tracking.agents[40].") for p in weight_paths)
    # the paths resolve in a recorded flight: agent 41's row has its weights and the plan's
    targets = fleet.targets(None)
    path = tmp_path / "dry.mcap"
    record_dry_run(path, fleet, plan_for(fleet, targets), targets, fly(fleet, targets, 1.0))
    tracking = [json.loads(e.data) for e in LogScan(path) if e.topic == "/fleet/tracking"]
    assert len(tracking) >= 10
    last = tracking[-1]
    assert last["agents"][40]["id"] == 41
    assert len(last["agents"][40]["weights"]) == len(last["agents"][40]["desired_weights"]) == 3
    assert len(last["agents"]) == 57 and last["max_error_m"] == max(a["error_m"] for a in last["agents"])
    for a in last["agents"][:5]:  # leaders: no weights
        assert a["weights"] == [] and a["desired_weights"] == []


def test_the_view_over_tls_takes_wss_only(tmp_path: Path) -> None:
    import ssl

    import websockets

    certs = tmp_path / "tls"
    subprocess.run(
        [
            "bash",
            str(REPO / "deploy" / "tls" / "make-certs.sh"),
            str(certs),
            "IP:127.0.0.1,DNS:localhost",
            "gcs",
        ],
        check=True,
        capture_output=True,
    )
    view = LiveView(
        Endpoint("127.0.0.1", 0), name="tls", tls_cert=certs / "router.pem", tls_key=certs / "router.key"
    )

    async def go() -> tuple[str, str]:
        ctx = ssl.create_default_context(cafile=str(certs / "ca.pem"))
        async with websockets.connect(view.url, subprotocols=["foxglove.sdk.v1"], ssl=ctx) as ws:
            first = json.loads(await ws.recv())["op"]
        try:
            async with websockets.connect(
                view.url.replace("wss://", "ws://"), subprotocols=["foxglove.sdk.v1"]
            ):
                plain = "accepted"
        except (websockets.InvalidHandshake, OSError, EOFError):
            plain = "refused"
        return first, plain

    try:
        assert view.url.startswith("wss://")
        assert asyncio.run(go()) == ("serverInfo", "refused")
    finally:
        view.close()
    with pytest.raises(LiveViewError, match="both"):
        LiveView(Endpoint("127.0.0.1", 0), name="half", tls_cert=certs / "router.pem")


def test_simulate_streams_the_dry_run_as_computed_with_the_log_s_scenes(tmp_path: Path, small_fleet) -> None:
    record = tmp_path / "dry.mcap"
    log = tmp_path / "simulate.log"
    cmd = ["-m", "gcs", "simulate", "--fleet", str(small_fleet.path), "--duration-s", "3", "--json"]
    cmd += [str(tmp_path / "sim.json"), "--record", str(record), "--foxglove", "127.0.0.1:0", "--speed", "10"]
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, *cmd], cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    try:
        url = _wait_for_line(log, r"live view on (ws://\S+)", proc, 60).group(1)
        assert "waiting for a viewer" in _wait_for_line(log, r"waiting for a viewer.*", proc, 30).group(0)
        seen = watch(url, 4.0)
        _wait_for_line(log, r"the view stays up until Ctrl-C", proc, 60)
        proc.send_signal(2)  # SIGINT: the view stops, and so does the command
        assert proc.wait(30) == 0, log.read_text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    ticks = 3 * small_fleet.mission.setpoint_rate_hz + 1
    assert seen.count("/agents/state") == 9 * ticks
    in_file: dict[str, list[tuple[int, bytes]]] = {}
    for e in LogScan(record):
        in_file.setdefault(e.topic, []).append((e.log_time_ns, e.data))
    for topic in ("/scene/fleet", "/tf", "/fleet/tracking", "/agents/coverage"):
        assert seen.messages[topic] == in_file[topic], topic


def test_a_log_cut_short_is_served_up_to_its_last_whole_chunk_with_a_warning(
    tmp_path: Path, dry_log: Path
) -> None:
    cut = tmp_path / "cut.mcap"
    data = dry_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    whole, part = load_served(dry_log, progress=False), load_served(cut, progress=False)
    assert part.warning is not None and "without its summary" in part.warning
    assert 0 < len(part.times_ns) < len(whole.times_ns)
    assert part.times_ns == whole.times_ns[: len(part.times_ns)]  # what it holds is the flight's start
    assert part.range_ns[1] < whole.range_ns[1]
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        load_served(empty, progress=False)


def test_an_ipv6_loopback_view_is_reachable(dry_run) -> None:
    if not socket.has_ipv6:
        pytest.skip("no IPv6 on this host")
    try:
        view = LiveView(Endpoint("::1", 0), name="v6")
    except LiveViewError as exc:
        pytest.skip(f"::1 cannot be bound here: {exc}")
    try:
        assert view.url.startswith("ws://[::1]:")
        view.advertise("/x", "test.X", b'{"type":"object"}')
        assert watch(view.url, 1.0).server_info["name"] == "v6"
    finally:
        view.close()
