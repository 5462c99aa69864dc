"""The ground station's MAVLink side: one link per vehicle (system 255), what each vehicle last
reported, and the commands the gcs sends."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from fleet.fleetfile import Fleet
from fleet.mavconn import MavConnection
from fleet.simpace import heartbeat_period_wall_s
from fleet.states import mode_name

M = mavlink2
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = M.MAV_COMP_ID_MISSIONPLANNER  # 190
TAKEOFF = M.MAV_LANDED_STATE_TAKEOFF
IN_AIR = M.MAV_LANDED_STATE_IN_AIR
#: What the gcs reads of each vehicle's telemetry; the rest is skipped unparsed.
WANTED = frozenset(
    {
        M.MAVLINK_MSG_ID_HEARTBEAT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_STATUSTEXT,
        M.MAVLINK_MSG_ID_PARAM_VALUE,
    }
)
#: A vehicle whose heartbeat is older than this (simulated seconds: wall seconds at real time)
#: is reported lost.
HEARTBEAT_TIMEOUT_S = 3.0


@dataclass
class VehicleView:
    """What one vehicle last told the gcs."""

    agent_id: int
    system_id: int
    heartbeat_wall: float = -math.inf
    mode: int = -1
    armed: bool = False
    system_status: int = 0
    landed_state: int = 0
    pos_m: np.ndarray | None = None
    vel_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sim_time_s: float = 0.0
    position_wall: float = -math.inf
    battery_pct: int = -1
    messages: int = 0
    arrivals: deque = field(default_factory=lambda: deque(maxlen=200))
    texts: deque = field(default_factory=lambda: deque(maxlen=20))
    acks: dict[int, int] = field(default_factory=dict)
    #: parameters the vehicle reported (PARAM_VALUE), by name
    params: dict[str, float] = field(default_factory=dict)
    #: HEARTBEAT_TIMEOUT_S in wall seconds (longer for a fleet simulated slower than real time)
    timeout_wall_s: float = HEARTBEAT_TIMEOUT_S

    def alive(self, now: float) -> bool:
        return now - self.heartbeat_wall <= self.timeout_wall_s

    def rate_hz(self, now: float, window_s: float = 2.0) -> float:
        """Messages per wall second over the last ``window_s`` (the link's quality)."""
        recent = [t for t in self.arrivals if now - t <= window_s]
        return len(recent) / window_s


class VehicleLinks:
    """MAVLink links to every vehicle of a fleet, as the ground station.

    Args:
        fleet: the fleet file (where each vehicle listens, its system id).
        position_rate_hz: LOCAL_POSITION_NED rate to ask every vehicle for.
        tap: called with ``(agent_id, message, "rx" | "tx")`` for every message received from
            or sent to a vehicle (the flight recorder); with a tap every message is decoded.
    """

    def __init__(
        self,
        fleet: Fleet,
        position_rate_hz: float = 10.0,
        tap: Callable[[int, object, str], None] | None = None,
        time_scale: float = 1.0,
    ) -> None:
        self.fleet = fleet
        self.position_rate_hz = position_rate_hz
        self.time_scale = time_scale
        self.tap = tap
        self.links: list[MavConnection] = []
        self.views: list[VehicleView] = []
        wanted = None if tap is not None else WANTED
        for v in fleet.vehicles:
            self.links.append(
                MavConnection(
                    f"udpout:{v.host}:{v.port}",
                    GCS_SYSTEM_ID,
                    GCS_COMPONENT_ID,
                    signing_key=fleet.signing_key,
                    wanted=wanted,
                )
            )
            view = VehicleView(v.agent_id, v.system_id)
            view.timeout_wall_s = HEARTBEAT_TIMEOUT_S / min(time_scale, 1.0)
            self.views.append(view)
        self._last_heartbeat = -math.inf
        self._rate_asked = np.full(len(self.links), -math.inf)
        self.events: list[tuple[int, str]] = []

    def filenos(self) -> list[tuple[int, int]]:
        return [(link.fileno(), k) for k, link in enumerate(self.links)]

    def service(self, k: int, now: float) -> None:
        """Read what vehicle ``k`` sent."""
        view = self.views[k]
        for msg in self.links[k].receive():
            if msg.get_srcSystem() != view.system_id or msg.get_srcComponent() != 1:
                continue
            if self.tap is not None:
                self.tap(view.agent_id, msg, "rx")
            view.messages += 1
            view.arrivals.append(now)
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                mode, armed = int(msg.custom_mode), bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                if view.mode != -1 and (mode != view.mode or armed != view.armed):
                    self.events.append(
                        (
                            view.agent_id,
                            f"mode {mode_name(view.mode)} -> {mode_name(mode)}{', armed' if armed else ', disarmed'}",
                        )
                    )
                view.heartbeat_wall = now
                view.mode, view.armed, view.system_status = mode, armed, int(msg.system_status)
            elif kind == "LOCAL_POSITION_NED":
                view.pos_m = np.array(frames.ned_to_map_xyz(msg.x, msg.y, msg.z))
                view.vel_m_s = np.array(frames.ned_to_map_xyz(msg.vx, msg.vy, msg.vz))
                view.sim_time_s = msg.time_boot_ms / 1000.0
                view.position_wall = now
            elif kind == "EXTENDED_SYS_STATE":
                view.landed_state = int(msg.landed_state)
            elif kind == "SYS_STATUS":
                view.battery_pct = int(msg.battery_remaining)
            elif kind == "COMMAND_ACK":
                view.acks[int(msg.command)] = int(msg.result)
            elif kind == "PARAM_VALUE":
                name = (
                    msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
                )
                view.params[name.split("\x00", 1)[0]] = float(msg.param_value)
            elif kind == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                view.texts.append(text)
                if msg.severity <= M.MAV_SEVERITY_WARNING:
                    self.events.append((view.agent_id, text))

    def keepalive(self, now: float) -> None:
        """GCS heartbeats at 1 Hz (of simulated time); ask for the position rate until positions
        flow."""
        if now - self._last_heartbeat >= heartbeat_period_wall_s(self.time_scale):
            self._last_heartbeat = now
            hb = M.MAVLink_heartbeat_message(
                M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
            )
            for k in range(len(self.links)):
                self._send(k, hb)
        for k, view in enumerate(self.views):
            # positions a second late (wall; as late as three periods at a slow speed factor):
            # ask again, no more often than that
            late_s = max(1.0, 3.0 / (self.position_rate_hz * self.time_scale))
            if now - view.position_wall > late_s and now - self._rate_asked[k] > late_s:
                self._rate_asked[k] = now
                self.command(
                    k,
                    M.MAV_CMD_SET_MESSAGE_INTERVAL,
                    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    1e6 / self.position_rate_hz,
                )

    def command(self, k: int, command: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.views[k].acks.pop(command, None)
        self._send(k, M.MAVLink_command_long_message(self.views[k].system_id, 1, command, 0, *p))

    def _send(self, k: int, msg) -> None:
        self.links[k].send(msg)
        if self.tap is not None:
            self.tap(self.views[k].agent_id, msg, "tx")  # packed by now: its header is filled in

    def request_param(self, k: int, name: str) -> None:
        """Ask vehicle ``k`` for one parameter by name (answered with PARAM_VALUE)."""
        v = self.views[k]
        self._send(k, M.MAVLink_param_request_read_message(v.system_id, 1, name.encode(), -1))

    def set_mode(self, k: int, mode: int) -> None:
        self.command(k, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def arm(self, k: int) -> None:
        self.command(k, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def takeoff(self, k: int, altitude_m: float) -> None:
        self.command(k, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    def positions(self, at_sim_s: float | None = None) -> np.ndarray:
        """``(N, 3)`` last known positions (NaN where none yet); with ``at_sim_s``, each carried
        by its velocity from its own time stamp to that moment of the simulation clock (at most
        0.1 s: further, a braking vehicle would be carried too far), so that positions received
        at different times compare."""
        pos = np.array([v.pos_m if v.pos_m is not None else (math.nan,) * 3 for v in self.views])
        if at_sim_s is None:
            return pos
        vel = np.array([v.vel_m_s for v in self.views])
        age = np.clip(at_sim_s - np.array([v.sim_time_s for v in self.views]), -0.1, 0.1)
        return pos + vel * age[:, None]

    def close(self) -> None:
        for link in self.links:
            link.close()


def wall() -> float:
    return time.time()
