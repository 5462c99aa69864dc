"""The fault drill of a live fleet (``gcs drill``, :mod:`gcs.drill`): the fleet under drill —
its processes, a Zenoh session and a watch on its safety — and the faults, each injected from
the outside and judged on whether the fleet stayed safe, the flight log is readable up to the
fault, and the fleet converged again.

It brings the fleet up as ``gcs up`` does (router, sitl, bridges, ``gcs run --record``, all
separate processes stopped by PID), and then, from the outside, through the same command lines,
Zenoh keys and MAVLink parameters an operator has:

* ``bridge``  SIGKILL of a first-layer follower's bridge; restart it;
* ``gcs``     SIGKILL of the ground station; a new one takes the fleet over (``on_gcs_loss``);
* ``router``  SIGKILL of the Zenoh router; restart it;
* ``vehicle`` the sitl stops answering for a vehicle for 8 s (``SIM_LINK_MUTE``);
* ``links``   every link drops one datagram in 5 at random and delays all by 40 ms (``SIM_LINK_DROP``,
  ``SIM_LINK_DELAY``) while the fleet flies a smaller mission; then the original again.

Safety is watched the whole time from the agents' own states on Zenoh (independent of the gcs):
the closest horizontal approach of two vehicles and the lowest altitude.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from scipy.spatial import cKDTree

from fleet import keys
from fleet.codecs import AgentState, CodecError
from fleet.fleetfile import Fleet
from fleet.mavconn import MavConnection
from fleet.states import BridgeStatus
from fleet.zsession import open_client
from gcs.supervisor import Supervisor
from gcs.up import BRIDGE_NICE

M = mavlink2
#: The faults, in the default order (see the module's text for each).
FAULTS = ("bridge", "gcs", "router", "vehicle", "links")
#: A vehicle within this of its planned position counts as arrived, metres.
NEAR_PLAN_M = 0.5
#: How often the watch looks at the fleet's positions, Hz.
WATCH_RATE_HZ = 10.0
#: Lower than this above home in coverage and a vehicle was not kept safe, metres.
SAFE_ALTITUDE_M = 2.0
#: The drill's MAVLink system id (a second ground station).
DRILL_SYSID = 253


class DrillError(Exception):
    """A step that could not go on (a process died, a timeout)."""


@dataclass
class FaultResult:
    """One fault's outcome."""

    fault: str
    detail: str = ""
    detected_s: float | None = None
    recovered_s: float | None = None
    min_separation_m: float | None = None
    min_altitude_m: float | None = None
    log: dict = field(default_factory=dict)
    ok: bool = False
    error: str = ""


class Watch:
    """Every agent's newest state from Zenoh, and the fleet's closest approach and lowest
    altitude since :meth:`reset` (airborne vehicles at one altitude, as the sitl judges)."""

    def __init__(self, session: zenoh.Session, fleet: Fleet) -> None:
        self.states: dict[int, AgentState] = {}
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys.all_agent_states(fleet.name), self._take)
        self.reset()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="drill-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / WATCH_RATE_HZ):
            self.sample()

    def _take(self, sample) -> None:
        try:
            st = AgentState.decode(sample.payload.to_bytes())
        except CodecError:
            return
        with self._lock:
            self.states[st.agent_id] = st

    def reset(self) -> None:
        """Forget the closest approach and lowest altitude seen so far."""
        self.min_sep_m = float("inf")
        self.min_alt_m = float("inf")

    def sample(self) -> None:
        """Take the newest states into the closest approach and the lowest altitude, metres."""
        with self._lock:
            pos = np.array([s.pos_m for s in self.states.values()]) if self.states else np.zeros((0, 3))
        if len(pos) < 2:
            return
        self.min_alt_m = min(self.min_alt_m, float(pos[:, 2].min()))
        d, _ = cKDTree(pos[:, :2]).query(pos[:, :2], k=2)  # all at the mission altitude
        self.min_sep_m = min(self.min_sep_m, float(d[:, 1].min()))

    def close(self) -> None:
        """Stop watching."""
        self._stop.set()
        self._thread.join(2.0)
        self._sub.undeclare()


class Drill:
    """The fleet under drill: its processes, a Zenoh session, and the steps."""

    def __init__(
        self, fleet: Fleet, out_dir: Path, stop: threading.Event, log: Callable[[str], None]
    ) -> None:
        self.fleet = fleet
        self.out = out_dir
        self.stop = stop
        self.say = log
        self.work = Path(tempfile.mkdtemp(prefix="covernet-drill-"))
        self.children = Supervisor(self.work)
        self.procs: dict[str, subprocess.Popen] = {}
        self.gcs_logs: list[Path] = []
        net = fleet.network
        out_degree = net.out_neighbours()
        followers = [a for a in range(1, net.n_agents + 1) if net.role(a) == "follower"]
        ranked = sorted(followers, key=lambda a: (-len(out_degree.get(a, [])), a))
        self.victim = ranked[0]
        self.muted = ranked[1] if len(ranked) > 1 else ranked[0]
        self.session: zenoh.Session | None = None
        self.watch: Watch | None = None
        self.t0 = time.monotonic()

    # ------------------------------------------------------------------------ processes

    def _start(self, key: str, args: list[str], nice: int = 0) -> None:
        n = sum(1 for name in self.children.names() if name.startswith(key))
        self.procs[key] = self.children.start(key, f"{key}-{n}", args, nice=nice)

    def _kill(self, key: str) -> None:
        proc = self.procs[key]
        if proc.poll() is None:
            proc.kill()  # SIGKILL by PID
            proc.wait(10)

    def start_gcs(self) -> Path:
        """Start a ``gcs run --record`` with a flight log of its own; the log's path."""
        path = self.out / f"gcs-{len(self.gcs_logs) + 1}.mcap"
        self.gcs_logs.append(path)
        self._start("gcs", ["-m", "gcs", "run", "--fleet", str(self.fleet.path), "--record", str(path)])
        return path

    def start_victim(self) -> None:
        """Start the victim's bridge, alone in its process (the bridge fault kills it)."""
        v = self.fleet.vehicle(self.victim)
        args = ["-m", "agent_bridge", "--id", str(v.agent_id), "--mavlink", f"udpout:{v.host}:{v.port}"]
        args += ["--router", self.fleet.zenoh.router, "--fleet-name", self.fleet.name]
        if self.fleet.signing_key_path is not None:
            args += ["--signing-key-file", str(self.fleet.signing_key_path)]
        self._start("victim", args, nice=BRIDGE_NICE)

    def bring_up(self) -> None:
        """Start every process, open the session and the watch, and wait (up to 180 s) for the
        fleet to fly at its plan. Raises DrillError if it does not."""
        f = self.fleet
        fleet_arg = ["--fleet", str(f.path)]
        self._start("router", ["-m", "gcs", "router", *fleet_arg])
        self._start("sitl", ["-m", "sitl.cli", *fleet_arg])
        others = [a for a in range(1, f.network.n_agents + 1) if a != self.victim]
        per = max(1, -(-len(others) // 12))
        for i in range(0, len(others), per):
            group = ",".join(str(a) for a in others[i : i + per])
            args = ["-m", "agent_bridge", *fleet_arg, "--ids", group, "--fleet-name", f.name]
            if f.signing_key_path is not None:
                args += ["--signing-key-file", str(f.signing_key_path)]
            self._start(f"bridges{i // per}", args, nice=BRIDGE_NICE)
        self.start_victim()
        self.start_gcs()
        self.session = open_client(f.zenoh.router, f.zenoh.config, 60.0, self.stop.is_set)
        self.watch = Watch(self.session, f)
        self.say(f"fleet {f.name}: {f.network.n_agents} agents; logs of the processes in {self.work}")
        self.wait("the fleet to take off and converge", self.near_plan, 180.0)

    def close(self) -> None:
        """Land the fleet (SIGTERM to the gcs) and stop every process."""
        if self.watch is not None:
            self.watch.close()
        if self.session is not None:
            self.session.close()
        gcs = self.procs.get("gcs")
        if gcs is not None and gcs.poll() is None:
            gcs.terminate()  # SIGTERM: the gcs lands the fleet and closes its log
            try:
                gcs.wait(120)
            except subprocess.TimeoutExpired:
                gcs.kill()
        self.children.stop(timeout_s=30.0)

    # -------------------------------------------------------------------------- observing

    def status(self) -> dict | None:
        """The running gcs's status document, or None when none answered within 2 s."""
        try:
            replies = [r for r in self.session.get(keys.gcs_status(self.fleet.name), timeout=2.0) if r.ok]
        except zenoh.ZError:
            return None
        return json.loads(replies[0].ok.payload.to_bytes()) if replies else None

    def wait(
        self, what: str, predicate: Callable[[dict | None], bool], timeout_s: float, expected_dead=()
    ) -> float:
        """Seconds until ``predicate(status)`` holds. Raises DrillError on timeout or death."""
        start = time.monotonic()
        last = None
        while time.monotonic() - start < timeout_s:
            if self.stop.is_set():
                raise DrillError("interrupted")
            dead = [k for k, p in self.procs.items() if p.poll() is not None and k not in expected_dead]
            if dead:
                raise DrillError(f"{', '.join(dead)} died (logs in {self.work})")
            last = self.status()
            if predicate(last):
                return time.monotonic() - start
            time.sleep(0.5)
        rows = [] if not last else [r for r in last["agents"] if (r["to_plan_m"] or 1e9) >= NEAR_PLAN_M][:5]
        raise DrillError(f"timed out after {timeout_s:.0f} s waiting for {what}; not there: {rows}")

    def near_plan(self, s: dict | None) -> bool:
        """The fleet flies and every vehicle is armed, its bridge active, within NEAR_PLAN_M of
        its plan."""
        return (
            bool(s)
            and s["stage"] == "flying"
            and all(
                r["armed"]
                and r["bridge"] == BridgeStatus.ACTIVE
                and r["to_plan_m"] is not None
                and r["to_plan_m"] < NEAR_PLAN_M
                for r in s["agents"]
            )
        )

    def set_param(self, agents, name: str, value: float) -> None:
        """Set a parameter on every vehicle of ``agents`` (an id or ids) over MAVLink, as a
        second ground station, asking again until each echoes the new value."""
        ids = [agents] if isinstance(agents, int) else list(agents)
        links = {}
        for a in ids:
            v = self.fleet.vehicle(a)
            links[a] = (
                v,
                MavConnection(f"udpout:{v.host}:{v.port}", DRILL_SYSID, 190, self.fleet.signing_key),
            )
        pending = set(ids)
        try:
            for _ in range(40):  # an impaired link loses some: ask again
                for a in pending:
                    v, link = links[a]
                    msg = M.MAVLink_param_set_message(
                        v.system_id, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32
                    )
                    link.send(msg)
                end = time.monotonic() + 0.3
                while pending and time.monotonic() < end:
                    for a in list(pending):
                        for msg in links[a][1].receive():
                            if (
                                msg.get_type() == "PARAM_VALUE"
                                and msg.param_id.split("\x00")[0] == name
                                and abs(msg.param_value - value) < 1e-3
                            ):
                                pending.discard(a)
                                break
                    time.sleep(0.01)
                if not pending:
                    return
            raise DrillError(f"vehicles {sorted(pending)[:8]} did not take {name} = {value}")
        finally:
            for _, link in links.values():
                link.close()

    def log_check(self, path: Path, fault_sim_s: float | None) -> dict:
        """``gcs log summary`` of a log (perhaps still being written, perhaps cut by a kill)."""
        out = subprocess.run(
            [sys.executable, "-m", "gcs", "log", "summary", str(path), "--json"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if out.returncode != 0:
            return {"file": str(path), "readable": False, "error": out.stderr.strip()[-300:]}
        doc = json.loads(out.stdout)
        end_s = doc["log"]["end_s"]
        return {
            "file": str(path),
            "readable": True,
            "complete": doc["complete"],
            "messages": doc["log"]["messages"],
            "end_s": end_s,
            "up_to_fault": fault_sim_s is None or end_s >= fault_sim_s - 1.5,
        }

    def sim_s(self) -> float | None:
        """The gcs's simulated time, s, or None when it did not answer."""
        s = self.status()
        return None if s is None else s["sim_time_s"]

    # ----------------------------------------------------------------------------- faults

    def run_fault(self, name: str) -> FaultResult:
        """Inject fault ``name`` (one of FAULTS), wait for the recovery, and judge it."""
        result = FaultResult(name)
        self.watch.reset()
        try:
            getattr(self, f"_fault_{name}")(result)
        except DrillError as exc:
            result.error = str(exc)
        w = self.watch
        result.min_separation_m = None if np.isinf(w.min_sep_m) else round(w.min_sep_m, 3)
        result.min_altitude_m = None if np.isinf(w.min_alt_m) else round(w.min_alt_m, 2)
        result.ok = (
            not result.error
            and result.recovered_s is not None
            and result.min_separation_m is not None
            and result.min_altitude_m is not None
            and result.min_altitude_m > SAFE_ALTITUDE_M
            and bool(result.log.get("readable"))
            and bool(result.log.get("up_to_fault"))
        )
        return result

    def _fault_bridge(self, r: FaultResult) -> None:
        a = self.victim
        descendants = self.fleet.network.out_neighbours().get(a, [])
        r.detail = f"bridge of agent {a} killed (listeners {descendants}), restarted after it is reported"
        fault_sim = self.sim_s()
        self._kill("victim")

        def reported(s):
            rows = {row["id"]: row for row in s["agents"]} if s else {}
            return (
                bool(rows)
                and rows[a]["bridge"] in ("gone", "stale")
                and all(rows[d]["bridge"] == BridgeStatus.HOLD for d in descendants)
            )

        r.detected_s = round(self.wait("the gcs to report the bridge gone", reported, 20.0, ("victim",)), 2)
        self.start_victim()
        r.recovered_s = round(self.wait("the fleet to converge again", self.near_plan, 60.0), 2)
        r.log = self.log_check(self.gcs_logs[-1], fault_sim)

    def _fault_gcs(self, r: FaultResult) -> None:
        policy = self.fleet.mission.on_gcs_loss
        r.detail = f"gcs killed (on_gcs_loss = {policy}); a new gcs started 5 s later"
        fault_sim = self.sim_s()
        self._kill("gcs")
        time.sleep(5.0)
        states = dict(self.watch.states)
        want = BridgeStatus.GCS_LOST if policy == "hold" else BridgeStatus.ACTIVE
        wrong = [a for a, st in states.items() if st.status != want]
        if wrong:
            raise DrillError(f"without a gcs, agents {wrong[:8]} report other than {want!r}")
        r.detected_s = 0.0
        killed_log = self.gcs_logs[-1]
        self.start_gcs()

        def taken_over(s):
            return bool(s) and s["stage"] == "flying" and self.near_plan(s)

        r.recovered_s = round(self.wait("the new gcs to take the fleet over", taken_over, 60.0), 2)
        r.log = self.log_check(killed_log, fault_sim)  # cut by the kill: read with a warning

    def _fault_router(self, r: FaultResult) -> None:
        r.detail = "Zenoh router killed, restarted after 2 s"
        fault_sim = self.sim_s()
        self._kill("router")
        time.sleep(2.0)
        self._start("router", ["-m", "gcs", "router", "--fleet", str(self.fleet.path)])
        r.detected_s = 0.0
        r.recovered_s = round(self.wait("everyone to reconnect and cover", self.near_plan, 60.0), 2)
        r.log = self.log_check(self.gcs_logs[-1], fault_sim)

    def _fault_vehicle(self, r: FaultResult) -> None:
        a = self.muted
        listeners = self.fleet.network.out_neighbours().get(a, [])
        r.detail = f"vehicle {a} silent for 8 s (listeners {listeners})"
        fault_sim = self.sim_s()
        self.set_param(a, "SIM_LINK_MUTE", 8.0)

        def reported(s):
            rows = {row["id"]: row for row in s["agents"]} if s else {}
            return (
                bool(rows)
                and rows[a]["link"] == "lost"
                and all(rows[d]["bridge"] == BridgeStatus.HOLD for d in listeners)
            )

        r.detected_s = round(self.wait("the vehicle reported lost", reported, 10.0), 2)
        r.recovered_s = round(self.wait("the vehicle back and the fleet covering", self.near_plan, 60.0), 2)
        r.log = self.log_check(self.gcs_logs[-1], fault_sim)

    def _fault_links(self, r: FaultResult) -> None:
        n = self.fleet.network.n_agents
        r.detail = "every link: one datagram in 5 dropped at random, 40 ms delay, while a 20 % smaller mission is flown"
        smaller = self.work / "smaller.toml"
        smaller.write_text(_scaled_mission(self.fleet.path.read_text(), 0.8))
        fault_sim = self.sim_s()
        everyone = range(1, n + 1)
        self.set_param(everyone, "SIM_LINK_DELAY", 40.0)
        self.set_param(everyone, "SIM_LINK_DROP", 5)
        version = self.status()["mission_version"]
        self._update(smaller)

        def settled(s):
            return bool(s) and s["mission_version"] == version + 1 and s["converged_s"] is not None

        r.detected_s = 0.0
        r.recovered_s = round(self.wait("the impaired fleet to settle on the new mission", settled, 120.0), 2)
        self.set_param(everyone, "SIM_LINK_DROP", 0)
        self.set_param(everyone, "SIM_LINK_DELAY", 0.0)
        self._update(self.fleet.path)
        self.wait("the fleet back on the original mission", self.near_plan, 60.0)
        r.log = self.log_check(self.gcs_logs[-1], fault_sim)

    def _update(self, fleet_file: Path) -> None:
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs",
                "cmd",
                "update",
                "--mission",
                str(fleet_file),
                "--fleet",
                str(self.fleet.path),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        if out.returncode != 0:
            raise DrillError(f"gcs cmd update: {out.stderr.strip()}")


def _scaled_mission(text: str, factor: float) -> str:
    """The fleet file with its leading polygon scaled by ``factor`` about the core."""
    import tomllib

    doc = tomllib.loads(text)
    m = doc["mission"]
    core = np.array(m["core"], dtype=float)
    boundary = core + (np.array(m["boundary"], dtype=float) - core) * factor
    rows = ", ".join("[" + ", ".join(f"{c:.3f}" for c in v) + "]" for v in boundary)
    new, count = re.subn(
        r"(?ms)^(\s*boundary\s*=\s*)\[\s*\[.*?\]\s*\]", lambda mt: f"{mt.group(1)}[{rows}]", text, count=1
    )
    if count != 1:
        raise DrillError("cannot find mission.boundary in the fleet file to scale it")
    return new
