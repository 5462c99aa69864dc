"""One vehicle's companion computer: its MAVLink link around the bridge's policy.

A :class:`Bridge` is the thin adapter between its vehicle's MAVLink link and its
:class:`agent_bridge.policy.BridgePolicy`: it reads the vehicle's positions into the policy,
keeps the link alive (heartbeat, position rate), and sends the policy's setpoints. The
:class:`agent_bridge.host.BridgeHost` that hosts it does the Zenoh I/O and the timing.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from agent_bridge.policy import BridgePolicy
from fleet import frames
from fleet.codecs import AgentState
from fleet.mavconn import MavConnection
from fleet.simpace import heartbeat_period_wall_s
from fleet.states import BridgeStatus

M = mavlink2

#: Position-only SET_POSITION_TARGET_LOCAL_NED (velocity, acceleration, yaw and yaw rate ignored).
POSITION_MASK = 0b110111111000
#: The companion computer's MAVLink component id.
COMPONENT_ID = M.MAV_COMP_ID_ONBOARD_COMPUTER
#: The vehicle messages a bridge reads; the rest of the telemetry is skipped unparsed.
WANTED = frozenset(
    {
        M.MAVLINK_MSG_ID_HEARTBEAT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_STATUSTEXT,
    }
)
#: Ask the vehicle for its position rate at most this often while it is silent, wall seconds.
INTERVAL_REQUEST_S = 1.0


class Bridge:
    """The MAVLink side of one agent's companion computer.

    Args:
        agent_id: the agent (paper numbering).
        mavlink_url: its vehicle, as a pymavlink URL (``udpout:127.0.0.1:5760``, a serial port).
        system_id: the vehicle's MAVLink system id if known (else learned from its heartbeat).
        signing_key: the MAVLink 2 signing key of the link, if it signs.
        weight_solver: ``"closed"`` or ``"osqp"`` (:class:`covernet.law.FollowerLaw`).
    """

    def __init__(
        self,
        agent_id: int,
        mavlink_url: str,
        system_id: int | None = None,
        signing_key: bytes | None = None,
        weight_solver: str = "closed",
    ) -> None:
        self.agent_id = agent_id
        self.url = mavlink_url
        self.policy = BridgePolicy(agent_id, system_id, weight_solver)
        self.link = MavConnection(
            mavlink_url,
            system_id or agent_id % 255 or 1,
            COMPONENT_ID,
            signing_key=signing_key,
            wanted=WANTED,
        )
        self.last_heartbeat_sent = -math.inf
        self.last_interval_request = -math.inf

    def service_link(self, now_wall: float) -> None:
        """Read the vehicle's messages into the policy; keep the link alive (heartbeat,
        position rate)."""
        p = self.policy
        for msg in self.link.receive():
            kind = msg.get_type()
            if msg.get_srcComponent() != 1:
                continue
            if p.vehicle_sysid is None and kind == "HEARTBEAT":
                p.vehicle_sysid = msg.get_srcSystem()
            if p.vehicle_sysid is not None and msg.get_srcSystem() != p.vehicle_sysid:
                continue
            if kind == "LOCAL_POSITION_NED":
                pos = frames.ned_to_map_xyz(msg.x, msg.y, msg.z)
                vel = frames.ned_to_map_xyz(msg.vx, msg.vy, msg.vz)
                if all(math.isfinite(c) for c in pos + vel):
                    p.on_position(np.array(pos), np.array(vel), msg.time_boot_ms / 1000.0, now_wall)
        if now_wall - self.last_heartbeat_sent >= heartbeat_period_wall_s(p.pace.rate()):
            self.link.send(
                M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
                )
            )
            self.last_heartbeat_sent = now_wall
        if not p.link_ok(now_wall) and now_wall - self.last_interval_request >= INTERVAL_REQUEST_S:
            self._request_position_rate()
            self.last_interval_request = now_wall

    def _request_position_rate(self) -> None:
        p = self.policy
        rate = p.mission.setpoint_rate_hz if p.mission else 20.0
        self.link.send(
            M.MAVLink_command_long_message(
                p.vehicle_sysid or 0,
                1,
                M.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                1e6 / rate,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def own_state(self, now_wall: float, rejected_elsewhere: int = 0) -> AgentState | None:
        """The state to publish this tick (see :meth:`BridgePolicy.own_state`);
        ``rejected_elsewhere``: payloads its host refused, added to its link's own count."""
        return self.policy.own_state(now_wall, rejected_elsewhere + self.link.link.stats.rejected)

    def send_setpoint(self, setpoint: np.ndarray, now_wall: float) -> None:
        """Send ``setpoint`` ``(3,)`` (map frame, metres) as a position target; count it, and
        the latency of the decision it carries."""
        p = self.policy
        ned = frames.map_to_ned_xyz(*setpoint)
        boot_ms = int(p.sim_time_s * 1000) & 0xFFFFFFFF
        self.link.send(
            M.MAVLink_set_position_target_local_ned_message(
                boot_ms,
                p.vehicle_sysid or 0,
                1,
                M.MAV_FRAME_LOCAL_NED,
                POSITION_MASK,
                float(ned[0]),
                float(ned[1]),
                float(ned[2]),
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )
        p.stats.setpoints += 1
        if p.status == BridgeStatus.ACTIVE and p.spec is not None and p.spec.role == "follower":
            p.note_sent((time.time() - now_wall) * 1e3)

    def close(self) -> None:
        self.link.close()
