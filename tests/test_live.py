"""The live fleet end to end, with real processes on loopback: a Zenoh router, the sitl,
agent-bridge processes and the gcs, talking real MAVLink over UDP and Zenoh over TCP.

* ``gcs up`` flies the built-in default mission (57 agents) to Algorithm 1's plan, and a
  small fleet to the plan of a CSV of targets it has never seen;
* on a 21-agent fleet flown by ``gcs run``: a bridge killed mid-flight (its descendants hold,
  the gcs reports it) and restarted rejoins; ``gcs cmd update`` is followed; a gcs killed
  mid-flight is replaced by a new one that takes the fleet over without re-arming it; SIGTERM
  lands the fleet.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from support import LIVE_FLIGHT, REPO, MavClient, Process, free_tcp_port, free_udp_base, write_fleet

from covernet.planning import plan
from covernet.targets import write_csv
from fleet import keys
from fleet.codecs import AgentState, CodecError
from fleet.fleetfile import Fleet, load
from fleet.zsession import open_client

pytestmark = [pytest.mark.slow, LIVE_FLIGHT]

VICTIM = 6  # a first-layer follower: its descendants listen to it


def _ports_free(fleet: Fleet) -> list[str]:
    """The vehicle and router ports some process still holds (empty: every child is gone)."""
    held = []
    for v in fleet.vehicles:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((v.host, v.port))
            except OSError:
                held.append(f"udp {v.port}")
    host, _, port = fleet.zenoh.router[4:].rpartition(":")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, int(port)))
        except OSError:
            held.append(f"tcp {port}")
    return held


def _default_fleet(tmp_path: Path) -> Path:
    """deploy/fleet.toml as it is, on ports nobody else uses."""
    text = (REPO / "deploy" / "fleet.toml").read_text()
    base = free_udp_base(57)
    text = text.replace("mavlink_base_port = 5760", f"mavlink_base_port = {base}")
    text = text.replace('router = "tcp/127.0.0.1:7447"', f'router = "tcp/127.0.0.1:{free_tcp_port()}"')
    assert str(base) in text and "7447" not in text
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    return path


def _gcs_up(fleet_path: Path, out: Path, log: Path, *extra: str, timeout_s: float = 300.0) -> dict:
    with log.open("wb") as f:
        rc = subprocess.run(
            [sys.executable, "-m", "gcs", "up", "--fleet", str(fleet_path), "--json", str(out), *extra],
            cwd=REPO,
            stdout=f,
            stderr=subprocess.STDOUT,
            timeout=timeout_s,
        ).returncode
    assert rc == 0, log.read_text()[-3000:]
    return json.loads(out.read_text())


def test_gcs_up_flies_the_default_mission_to_the_plan(tmp_path: Path) -> None:
    fleet_path = _default_fleet(tmp_path)
    log = tmp_path / "flight.mcap"
    doc = _gcs_up(
        fleet_path, tmp_path / "up.json", tmp_path / "up.log", "--until", "converged", "--record", str(log)
    )
    flight = doc["flight"]
    assert len(doc["agents"]) == 57
    assert flight["converged_0p5_s"] is not None and flight["converged_0p5_s"] <= 15.0, flight
    assert flight["final_max_error_m"] < 0.5
    for agent in doc["agents"]:
        err = np.linalg.norm(np.subtract(agent["final_position"], agent["desired_position"]))
        assert err < 0.5, (agent["id"], err)
    # the fleet file's [mission.separation] (1.0 m), judged on the sitl's ground truth of every
    # physics step of the whole flight (1.64-1.66 m in the flights measured for README.md)
    keep_m = load(fleet_path).mission.separation.min_m
    assert flight["min_separation_m"] >= keep_m, flight["min_separation"]
    assert flight["min_separation"]["source"].startswith("sitl")
    assert flight["min_separation_observed_m"] >= keep_m - 0.1  # telemetry's view
    assert doc["processes"]["bridges"]["separation_acts"] > 0
    # every vehicle reported its WPNAV_ACCEL, and brakes as the mission counts on
    assert flight["braking"]["ok"] and flight["braking"]["checked"] == 57, flight["braking"]
    kinds = doc["resources"]["by_kind"]
    assert set(kinds) == {"router", "sitl", "agent-bridge", "gcs"}
    assert all(e["cpu_s"] > 0 and e["peak_rss_mb_max"] > 10 for e in kinds.values())
    assert sum(e["processes"] for e in kinds.values()) >= 3
    assert doc["processes"]["bridges"]["reported"] == 57
    # setpoints per simulated second (a lagging sitl slows the bridges' tick, fleet/simpace.py)
    sim_rate = (
        doc["processes"]["bridges"]["setpoint_rate_hz_median"] / doc["processes"]["sitl"]["real_time_factor"]
    )
    assert sim_rate > 15.0, sim_rate
    assert _ports_free(load(fleet_path)) == [], "gcs up left a child running"
    recorder = doc["recorder"]  # what the recorder wrote by the end of the flight
    assert recorder["path"] == str(log) and recorder["dropped"] == 0
    assert recorder["messages"] > 57 * 100 and 0 < recorder["bytes"] <= log.stat().st_size
    # the flight log tells the same story as gcs up
    rc, review, err = _log_summary(log)
    assert rc == 0, err
    assert review["complete"] is True
    got = review["flight"]
    # Two observers of one flight: gcs up judges the gcs's MAVLink telemetry at 20 Hz, the log
    # the bridges' own timestamped states. "Below 0.5 m and staying below" moves with one late
    # sample of either (7.0 s against 7.64 s in one CI run), and a gcs starved of CPU misses
    # whole seconds of its view (an 8 s gap on a loaded machine put it at 11.95 s against the
    # log's 7.2 s): the 0.5 m times agree to a second beyond the gcs's largest gap.
    slack_s = 1.0 + flight["largest_view_gap_s"]
    assert abs(got["converged_0p5_s"] - flight["converged_0p5_s"]) <= slack_s, (got, flight)
    assert abs(got["final_max_error_m"] - flight["final_max_error_m"]) <= 0.05
    assert abs(got["min_separation_m"] - flight["min_separation_observed_m"]) <= 0.3
    finals = {a["id"]: a["final_position"] for a in review["agents"]}
    for agent in doc["agents"]:
        assert np.linalg.norm(np.subtract(finals[agent["id"]], agent["final_position"])) < 0.1


def test_gcs_up_with_targets_from_a_csv_never_seen(tmp_path: Path) -> None:
    rng = np.random.default_rng(20261213)
    centres = rng.uniform(-30, 30, size=(3, 2))
    pts = np.concatenate([c + rng.normal(0, 6, size=(60, 2)) for c in centres])
    pts = np.clip(pts, -49, 49)
    csv = tmp_path / "targets.csv"
    csv.write_text(
        "x,y,z,intensity\n" + "".join(f"{x:.3f},{y:.3f},0,{rng.uniform(0.2, 1.0):.3f}\n" for x, y in pts)
    )
    # a mission that counts on harder braking than the sitl's vehicles give (WPNAV_ACCEL 5 m/s²)
    fleet_path = write_fleet(
        tmp_path / "fleet.toml",
        free_udp_base(9),
        layers=1,
        name="csv",
        router_port=free_tcp_port(),
        extra="[mission.separation]\nbrake_m_s2 = 6.0",
    )
    doc = _gcs_up(
        fleet_path, tmp_path / "up.json", tmp_path / "up.log", "--targets", str(csv), "--until", "converged"
    )
    braking = doc["flight"]["braking"]
    assert not braking["ok"] and {int(a) for a in braking["under"]} == set(range(1, 10)), braking
    assert set(braking["under"].values()) == {5.0}
    said = [e["text"] for e in doc["events"] if e["kind"] == "separation"]
    assert any(t.startswith("WARNING: 9 vehicle(s) brake softer") for t in said), said
    assert "WARNING: 9 vehicle(s) brake softer" in (tmp_path / "up.log").read_text()
    fleet = load(fleet_path)
    targets = fleet.targets(csv)
    m = fleet.mission
    expected = plan(fleet.network, targets, m.centroid, m.regeneration_sigma_m, m.regeneration_resolution)
    for agent in doc["agents"]:
        desired = expected.desired_positions[agent["id"] - 1]
        assert np.allclose(agent["desired_position"], desired, atol=1e-6), "the plan is not the CSV's"
        assert np.linalg.norm(np.subtract(agent["final_position"], desired)) < 0.5
    assert doc["flight"]["converged_0p5_s"] <= 15.0


# ------------------------------------------------------------------ a fleet flown by gcs run


class LiveFleet:
    """A 21-agent fleet: router, sitl, the victim's bridge alone, the other bridges in one
    process, and ``gcs run``; every process stopped by its PID at the end."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.path = write_fleet(
            tmp / "fleet.toml", free_udp_base(21), layers=2, name="live", router_port=free_tcp_port()
        )
        # the world as a file: a built-in shape is scaled to the mission's polygon, and the
        # mission update below changes the polygon but not the world
        write_csv(load(self.path).targets(), tmp / "world.csv")
        with self.path.open("a") as f:
            f.write('[world]\ntargets = "world.csv"\n')
        self.fleet = load(self.path)
        self.original = self.path.read_text()
        self.procs: dict[str, Process] = {}
        self.started: dict[str, int] = {}  # how many of each were started (one log each)
        self.expected_dead: set[str] = set()
        fleet_arg = ["--fleet", str(self.path)]
        self.start("router", ["-m", "gcs", "router", *fleet_arg])
        self.start("sitl", ["-m", "sitl.cli", *fleet_arg])
        others = ",".join(str(a) for a in range(1, 22) if a != VICTIM)
        self.start("bridges", ["-m", "agent_bridge", *fleet_arg, "--ids", others])
        self.start_victim()
        self.gcs_log = self.start_gcs()
        self.session = open_client(self.fleet.zenoh.router, None, 30.0)

    def start(self, name: str, args: list[str]) -> Process:
        n = self.started[name] = self.started.get(name, -1) + 1
        self.procs[name] = proc = Process(args, self.tmp / f"{name}-{n}.log")
        return proc

    def start_gcs(self) -> Path:
        """``gcs run`` recording to a file of its own (a rerun test kills a later gcs); its path."""
        record = self.tmp / f"gcs-{self.started.get('gcs', -1) + 2}.mcap"
        self.start("gcs", ["-m", "gcs", "run", "--fleet", str(self.path), "--record", str(record)])
        return record

    def start_victim(self) -> Process:
        v = self.fleet.vehicle(VICTIM)
        return self.start(
            "victim",
            [
                "-m",
                "agent_bridge",
                "--id",
                str(VICTIM),
                "--mavlink",
                f"udpout:{v.host}:{v.port}",
                "--router",
                self.fleet.zenoh.router,
                "--fleet-name",
                self.fleet.name,
            ],
        )

    def status(self) -> dict | None:
        replies = [
            r for r in self.session.get(keys.gcs_status(self.fleet.name), timeout=3.0) if r.ok is not None
        ]
        return json.loads(replies[0].ok.payload.to_bytes()) if replies else None

    def wait(self, what: str, predicate: Callable[[dict], bool], timeout_s: float) -> dict:
        end = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < end:
            s = self.status()
            if s is not None:
                last = s
                if predicate(s):
                    return s
            for name, p in self.procs.items():
                assert p.alive() or name in self.expected_dead, f"{name} died:\n{p.log()[-2000:]}"
            time.sleep(0.5)
        raise AssertionError(f"timed out waiting for {what}; last status: {json.dumps(last)[-3000:]}")

    def close(self) -> None:
        self.session.close()
        # the gcs is not given the fleet's landing to wait for (test_sigterm_lands_the_fleet
        # owns that, and has stopped it already when every test ran)
        if "gcs" in self.procs:
            self.procs["gcs"].kill()
        for p in reversed(list(self.procs.values())):
            p.stop(timeout_s=60.0)


def _all_near_plan(s: dict, tol_m: float = 0.5) -> bool:
    return all(r["to_plan_m"] is not None and r["to_plan_m"] < tol_m for r in s["agents"])


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> Iterator[LiveFleet]:
    fleet = LiveFleet(tmp_path_factory.mktemp("live"))
    try:
        yield fleet
    finally:
        fleet.close()


def test_gcs_run_brings_the_fleet_up_and_converges(live: LiveFleet) -> None:
    s = live.wait("convergence", lambda s: s["converged_s"] is not None, 120.0)
    assert s["stage"] == "flying" and s["phase"] == "coverage"
    assert _all_near_plan(s)
    assert all(r["armed"] and r["mode"] == "GUIDED" and r["bridge"] == "active" for r in s["agents"])


def test_a_killed_bridge_is_reported_its_descendants_hold_and_it_rejoins(live: LiveFleet) -> None:
    listeners = live.fleet.network.out_neighbours()[VICTIM]
    assert listeners
    victim = live.procs["victim"]
    before = next(r for r in live.status()["agents"] if r["id"] == VICTIM)["pos"]
    victim.kill()  # SIGKILL by PID: no goodbye
    live.expected_dead = {"victim"}

    def reported(s: dict) -> bool:
        rows = {r["id"]: r for r in s["agents"]}
        return rows[VICTIM]["bridge"] == "gone" and all(rows[a]["bridge"] == "hold" for a in listeners)

    s = live.wait("the gcs to report the dead bridge and its listeners holding", reported, 20.0)
    assert any("vanished" in e["text"] for e in s["events"])
    time.sleep(4.0)  # past the vehicle's 3 s guided timeout: it holds where it was
    rows = {r["id"]: r for r in live.status()["agents"]}
    assert rows[VICTIM]["armed"] and rows[VICTIM]["link"] == "ok"
    assert np.linalg.norm(np.subtract(rows[VICTIM]["pos"], before)) < 0.5
    for a in listeners:
        assert rows[a]["to_plan_m"] < 0.5  # holding their last safe setpoint, not drifting

    live.start_victim()
    live.expected_dead = set()
    s = live.wait(
        "the restarted bridge to rejoin",
        lambda s: all(r["bridge"] == "active" for r in s["agents"]) and _all_near_plan(s),
        40.0,
    )
    assert next(r for r in s["agents"] if r["id"] == VICTIM)["zone"] is not None


def _update(live: LiveFleet, fleet_file: Path) -> subprocess.CompletedProcess:
    """``gcs cmd update --mission fleet_file``, as an operator types it."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "cmd",
            "update",
            "--mission",
            str(fleet_file),
            "--fleet",
            str(live.path),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_a_mission_update_mid_flight_is_followed(live: LiveFleet) -> None:
    version = live.status()["mission_version"]
    new = live.tmp / "smaller.toml"
    new.write_text(
        live.path.read_text().replace(
            "boundary = [[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]",
            "boundary = [[-35.0, -35.0], [35.0, -35.0], [35.0, 35.0], [-35.0, 35.0]]",
        )
    )
    out = _update(live, new)
    assert out.returncode == 0, out.stderr
    expected = load(new)
    m = expected.mission
    world = live.fleet.targets()
    desired = plan(
        expected.network, world, m.centroid, m.regeneration_sigma_m, m.regeneration_resolution
    ).desired_positions

    def flown(s: dict) -> bool:
        return s["mission_version"] == version + 1 and all(
            r["pos"] is not None and np.linalg.norm(np.subtract(r["pos"], desired[r["id"] - 1])) < 0.5
            for r in s["agents"]
        )

    s = live.wait("the fleet to fly the new mission", flown, 60.0)
    assert _all_near_plan(s)  # the gcs judges against the new plan too
    corner = next(r for r in s["agents"] if r["id"] == 1)["pos"]
    assert np.allclose(np.abs(corner[:2]), 35.0, atol=0.5)
    # a wrong fleet file is refused with a one-line reason, and nothing changes
    bad = live.tmp / "other.toml"
    bad.write_text(new.read_text().replace('name = "live"', 'name = "other"'))
    out = _update(live, bad)
    assert out.returncode == 1 and "fleet 'other'" in out.stderr and "Traceback" not in out.stderr
    assert live.status()["mission_version"] == version + 1
    live.path.write_text(new.read_text())  # the fleet file says what the fleet flies now


def _log_summary(path: Path) -> tuple[int, dict, str]:
    out = subprocess.run(
        [sys.executable, "-m", "gcs", "log", "summary", str(path), "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return out.returncode, json.loads(out.stdout) if out.returncode == 0 else {}, out.stderr


def test_a_restarted_gcs_takes_the_fleet_over_without_re_arming(live: LiveFleet) -> None:
    live.wait("the fleet at its plan", _all_near_plan, 60.0)
    time.sleep(2.5)  # past the recorder's 1 s flush: the log holds the fleet at its plan
    old = live.status()
    killed, killed_log = live.procs["gcs"], live.gcs_log
    killed.kill()  # SIGKILL: no landing, no closing of its flight log
    killed_at_sim_s = old["sim_time_s"]
    live.expected_dead = {"gcs"}
    time.sleep(3.0)  # the fleet goes on covering on its own meanwhile
    live.gcs_log = live.start_gcs()

    # the killed gcs's log: read up to the kill (less a second), with a warning; repair makes it whole
    rc, doc, err = _log_summary(killed_log)
    assert rc == 0, err
    assert doc["complete"] is False and doc["warning"]
    why = (doc["log"], killed_at_sim_s, old["recorder"], killed.log()[-3000:])
    assert doc["log"]["end_s"] >= killed_at_sim_s - 1.5, why
    assert doc["log"]["messages"] >= 0.9 * old["recorder"]["messages"], why
    assert doc["flight"]["converged_0p5_s"] is not None, why
    kinds = {e["kind"] for e in doc["events"]}
    # the first gcs brought the fleet up; one that took it over (a rerun kills that one) probed
    assert ({"stage", "converged", "mission"} if killed_log.name == "gcs-1.mcap" else {"probe"}) <= kinds, (
        kinds
    )
    repaired = killed_log.with_suffix(".fixed.mcap")
    out = subprocess.run(
        [sys.executable, "-m", "gcs", "log", "repair", str(killed_log), "--out", str(repaired)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    with repaired.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == doc["log"]["messages"]
    live.expected_dead = set()
    s = live.wait(
        "the new gcs to take over",
        lambda s: s["stage"] == "flying" and s["mission_version"] > old["mission_version"],
        30.0,
    )
    texts = [e["text"] for e in s["events"]]
    assert any("taking it over" in t for t in texts), texts
    assert not any(t.startswith(("guided done", "arm done", "takeoff done")) for t in texts), texts
    assert s["phase"] == "coverage"
    s = live.wait(
        "the fleet under the new gcs",
        lambda s: all(r["armed"] and r["bridge"] == "active" for r in s["agents"]) and _all_near_plan(s),
        30.0,
    )
    assert not any("disarmed" in e["text"] for e in s["events"])


def _fleet_states(live: LiveFleet, seconds: float) -> dict[int, AgentState]:
    """The newest state of every agent heard on Zenoh within ``seconds`` (no gcs needed)."""
    got: dict[int, AgentState] = {}

    def take(sample) -> None:
        try:
            st = AgentState.decode(sample.payload.to_bytes())
        except CodecError:
            return
        got[st.agent_id] = st

    sub = live.session.declare_subscriber(keys.all_agent_states(live.fleet.name), take)
    try:
        time.sleep(seconds)
    finally:
        sub.undeclare()
    return dict(got)


def test_with_on_gcs_loss_hold_the_fleet_holds_until_a_gcs_is_back(live: LiveFleet) -> None:
    """A new mission with ``on_gcs_loss = "hold"`` sends the fleet into transit; the gcs is
    killed at once. The bridges see its liveliness token go, hold where they are (far from the
    new plan) and say so; a new gcs takes the fleet over and it covers the new plan."""
    # run alone (-k), it would find the fleet still coming up
    live.wait("the fleet to fly", lambda s: s["stage"] == "flying" and s["phase"] == "coverage", 120.0)
    text = re.sub(r"(?m)^on_gcs_loss = .*\n", "", live.path.read_text())  # a rerun finds it there
    # a mission far from the one flying (a rerun finds this test's own mission flying)
    core = "core = [10.0, 10.0]" if "core = [10.0, 10.0]" not in text else "core = [-10.0, -10.0]"
    held = live.tmp / "hold.toml"
    held.write_text(
        re.sub(
            r"(?m)^core = .*$", core, text.replace("[mission]\n", '[mission]\non_gcs_loss = "hold"\n', 1)
        ).replace(
            "boundary = [[-35.0, -35.0], [35.0, -35.0], [35.0, 35.0], [-35.0, 35.0]]",
            "boundary = [[-45.0, -45.0], [45.0, -45.0], [45.0, 45.0], [-45.0, 45.0]]",
        )
    )
    expected = load(held)
    assert expected.mission.on_gcs_loss == "hold"
    m = expected.mission
    desired = plan(
        expected.network, live.fleet.targets(), m.centroid, m.regeneration_sigma_m, m.regeneration_resolution
    ).desired_positions
    out = _update(live, held)
    assert out.returncode == 0, out.stderr
    time.sleep(0.3)  # the new mission on its way to every bridge
    live.procs["gcs"].kill()  # SIGKILL in transit
    live.expected_dead = {"gcs"}
    live.path.write_text(held.read_text())
    try:
        time.sleep(3.0)  # GCS_LOSS_S and the vehicles' braking
        first = _fleet_states(live, 1.0)
        assert len(first) == live.fleet.network.n_agents
        assert all(st.status == "gcs-lost" for st in first.values()), {
            a: st.status for a, st in first.items()
        }
        time.sleep(2.0)
        second = _fleet_states(live, 1.0)
        moved = {a: float(np.linalg.norm(np.subtract(second[a].pos_m, first[a].pos_m))) for a in first}
        speed = {a: float(np.linalg.norm(second[a].vel_m_s)) for a in second}
        worst = sorted(moved, key=moved.get)[-3:]
        # holding, not covering: at rest but for what the braking's tail and the separation
        # leave (a pair that stopped closer than 1.2 m is pushed apart, up to 0.6 m each; the
        # core leader, the fastest in transit, was still finishing its braking curve, 1.24 m
        # in this window in one run), and far from the new plan
        assert max(moved.values()) < 2.0, [(a, moved[a], speed[a]) for a in worst]
        assert max(speed.values()) < 0.5, [(a, moved[a], speed[a]) for a in worst]
        far = max(np.linalg.norm(np.subtract(second[a].pos_m, desired[a - 1])) for a in second)
        assert far > 2.0, far  # the new plan was not reached without a gcs
    finally:  # pass or fail, the fleet the next tests share gets its gcs back
        live.gcs_log = live.start_gcs()
        live.expected_dead = set()

    def covering(s: dict) -> bool:
        return all(
            r["bridge"] == "active"
            and r["pos"] is not None
            and np.linalg.norm(np.subtract(r["pos"], desired[r["id"] - 1])) < 0.5
            for r in s["agents"]
        )

    s = live.wait("the fleet to cover the new plan under a new gcs", covering, 60.0)
    assert not any(t["text"].startswith(("arm done", "takeoff done")) for t in s["events"])


def _set_params(live: LiveFleet, agents: Iterable[int], *params: tuple[str, float]) -> None:
    """Set ``params`` (name, value), in order, on each of ``agents`` from a second ground station
    per vehicle; every client says hello first, so that no vehicle's 1 Hz heartbeat is waited
    for one after another."""
    clients = {a: MavClient(live.fleet.vehicle(a).port, system_id=254) for a in agents}
    try:
        for c in clients.values():
            c.heartbeat()
        for c in clients.values():
            c.connect()
        for agent, c in clients.items():
            for name, value in params:
                reply = c.set_param_confirmed(name, value, timeout_s=30.0)
                assert reply is not None, f"{name} = {value} on agent {agent}: no PARAM_VALUE in 30 s"
    finally:
        for c in clients.values():
            c.close()


def _set_param(live: LiveFleet, agent: int, name: str, value: float) -> None:
    _set_params(live, [agent], (name, value))


def test_a_lost_vehicle_is_reported_and_its_listeners_hold(live: LiveFleet) -> None:
    lost = 7  # a first-layer follower: others listen to it
    listeners = live.fleet.network.out_neighbours()[lost]
    _set_param(live, lost, "SIM_LINK_MUTE", 8.0)  # the sitl stops answering for it for 8 s

    def reported(s: dict) -> bool:
        rows = {r["id"]: r for r in s["agents"]}
        return (
            rows[lost]["link"] == "lost"
            and rows[lost]["bridge"] == "link-lost"
            and all(rows[a]["bridge"] == "hold" for a in listeners)
        )

    s = live.wait("the gcs and the bridges to report the lost vehicle", reported, 8.0)
    rows = {r["id"]: r for r in s["agents"]}
    assert all(rows[a]["to_plan_m"] < 0.5 for a in listeners)  # holding a safe setpoint
    live.wait(
        "the vehicle back and the fleet covering again",
        lambda s: (
            all(r["link"] == "ok" and r["bridge"] == "active" for r in s["agents"]) and _all_near_plan(s)
        ),
        40.0,
    )


def test_packet_loss_and_delay_slow_the_fleet_but_it_converges(live: LiveFleet) -> None:
    every = range(1, live.fleet.network.n_agents + 1)
    # every datagram 40 ms late, both ways, and one in 5 lost at random
    _set_params(live, every, ("SIM_LINK_DELAY", 40.0), ("SIM_LINK_DROP", 5))
    try:
        version = live.status()["mission_version"]
        bigger = live.tmp / "bigger.toml"
        bigger.write_text(live.original)
        out = _update(live, bigger)
        assert out.returncode == 0, out.stderr
        live.path.write_text(live.original)
        # every link up and every vehicle armed at the same moment as the fleet converged (at
        # one in 5 lost at random, three heartbeats in a row go missing now and then)
        s = live.wait(
            "the impaired fleet to fly the new mission",
            lambda s: (
                s["mission_version"] == version + 1
                and _all_near_plan(s)
                and s["converged_s"] is not None
                and all(r["link"] == "ok" and r["armed"] for r in s["agents"])
            ),
            90.0,
        )
        assert not any(e["kind"] == "stage" and "timed out" in e["text"] for e in s["events"])
    finally:  # pass or fail, the fleet the next tests share gets clean links back
        _set_params(live, every, ("SIM_LINK_DROP", 0), ("SIM_LINK_DELAY", 0.0))


def test_the_geofence_holds_a_vehicle_whose_target_lies_beyond_it(live: LiveFleet) -> None:
    """Leader 1 sits at a corner of the square, 70.7 m from home, inside a 75 m fence; a new
    mission over a 60 m square puts its target 84.9 m out. The autopilot pulls the target
    inside (as ArduCopter's fence avoidance does) and the vehicle never crosses the circle;
    with the old mission and fence back the fleet covers again."""
    fence_m = 75.0
    _set_param(live, 1, "FENCE_RADIUS", fence_m)
    wide = live.tmp / "wide.toml"
    wide.write_text(
        live.original.replace(
            "boundary = [[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]",
            "boundary = [[-60.0, -60.0], [60.0, -60.0], [60.0, 60.0], [-60.0, 60.0]]",
        )
    )
    assert np.hypot(*load(wide).network.leader_positions[0][:2]) > fence_m + 5.0
    out = _update(live, wide)
    assert out.returncode == 0, out.stderr
    farthest, row = 0.0, None
    end = time.monotonic() + 12.0
    while time.monotonic() < end:
        row = next(r for r in live.status()["agents"] if r["id"] == 1)
        farthest = max(farthest, float(np.hypot(row["pos"][0], row["pos"][1])))
        time.sleep(0.3)
    assert fence_m - 4.0 < farthest <= fence_m, farthest  # out to the fence, not beyond it
    assert row["armed"] and row["mode"] == "GUIDED", row  # no breach, so no RTL
    back = live.tmp / "back.toml"
    back.write_text(live.original)
    out = _update(live, back)
    assert out.returncode == 0, out.stderr
    _set_param(live, 1, "FENCE_RADIUS", 300.0)
    live.wait("the fleet covering the old mission again", _all_near_plan, 40.0)


def test_a_restarted_router_is_found_again_by_everyone(live: LiveFleet) -> None:
    router = live.procs["router"]
    router.kill()  # SIGKILL by PID: every session loses its link at once
    live.expected_dead = {"router"}
    time.sleep(2.0)
    live.start("router", ["-m", "gcs", "router", "--fleet", str(live.path)])
    live.expected_dead = set()
    # the vehicles fly on meanwhile: no setpoints for up to the guided timeout, then they hold
    s = live.wait(
        "bridges, sitl and gcs to reconnect and cover again",
        lambda s: all(r["bridge"] == "active" and r["armed"] for r in s["agents"]) and _all_near_plan(s),
        45.0,
    )
    assert s["stage"] == "flying" and s["phase"] == "coverage"
    assert all(r["zone"] is not None for r in s["agents"] if r["role"] == "follower")


def test_sigterm_lands_the_fleet(live: LiveFleet) -> None:
    gcs = live.procs["gcs"]
    rc = gcs.stop(timeout_s=90.0)  # SIGTERM: land every vehicle, wait for them to disarm
    assert rc == 0, gcs.log()[-2000:]
    log = gcs.log()
    assert "still armed" not in log
    assert "land: gcs stopping" in log
    rc, doc, err = _log_summary(live.gcs_log)  # the last gcs, closed cleanly: a complete log
    assert rc == 0, err
    assert doc["complete"] is True and doc["warning"] is None
    assert any(e["text"].startswith("land") for e in doc["events"])


def test_the_deploy_zenoh_configs_carry_a_fleet(tmp_path: Path) -> None:
    """deploy/zenoh-router.json5 and deploy/zenoh-client.json5, as shipped (port aside)."""
    port = free_tcp_port()
    client = tmp_path / "client.json5"
    client.write_text(
        (REPO / "deploy" / "zenoh-client.json5").read_text().replace("127.0.0.1:7447", f"127.0.0.1:{port}")
    )
    router = Process(
        [
            "-m",
            "gcs",
            "router",
            "--config",
            str(REPO / "deploy" / "zenoh-router.json5"),
            "--listen",
            f"tcp/127.0.0.1:{port}",
        ],
        tmp_path / "router.log",
    )
    try:
        a = open_client("tcp/127.0.0.1:0", client, 20.0)
        b = open_client("tcp/127.0.0.1:0", client, 20.0)
        got: list[bytes] = []
        sub = b.declare_subscriber("covernet/t/agent/1/state", lambda s: got.append(s.payload.to_bytes()))
        end = time.monotonic() + 10.0
        while not got and time.monotonic() < end:
            a.put("covernet/t/agent/1/state", b"hello")
            time.sleep(0.1)
        sub.undeclare()
        a.close()
        b.close()
        assert got and got[0] == b"hello"
        end = time.monotonic() + 10.0  # the router logs right after it listens; it may lag a little
        while f"tcp/127.0.0.1:{port}" not in router.log() and time.monotonic() < end:
            time.sleep(0.1)
        assert f"tcp/127.0.0.1:{port}" in router.log()
    finally:
        assert router.stop() == 0
