"""What a vehicle does with a COMMAND_LONG or COMMAND_INT: arm and disarm, take off, land, return,
loiter, change mode, set, get and request messages, fence, yaw and speed. Each command answers a
MAV_RESULT (:class:`~sitl.answers.Answer`) and may name a message to send after the ack.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from sitl.answers import ACCEPTED, DENIED, TEMPORARILY_REJECTED, UNSUPPORTED, Answer
from sitl.autopilot import FORCE_DISARM, GUIDED, LOITER
from sitl.simulator import FleetSim
from sitl.telemetry import ON_REQUEST, STREAMED

M = mavlink2

#: Commands answered by their ack and then the message they ask for.
COMMANDS_ACK_ONLY = {
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION,
}


def execute(
    sim: FleetSim, v: int, command: int, p: list[float], send: Callable[[int, object], None]
) -> tuple[Answer, int | None]:
    """Run one command on vehicle ``v``.

    Args:
        sim: the simulated fleet the command acts on.
        v: the vehicle's index.
        command: the MAV_CMD.
        p: its seven parameters (COMMAND_INT's x, y, z as floats, unscaled).
        send: ``send(v, msg)`` sends a message to all of the vehicle's clients (the answer of
            MAV_CMD_GET_MESSAGE_INTERVAL).

    Returns:
        The answer, and the id of a message to send after the ack (or None).
    """
    ap = sim.autopilot
    pos = sim.dynamics.pos_m[v].copy()
    if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
            return Answer(DENIED, "Arm: param1 must be 0 or 1"), None
        force = p[1] == FORCE_DISARM
        if p[0] == 1.0:
            return ap.arm(v, pos, float(sim.battery.voltage_v[v]), force), None
        return ap.disarm(v, pos, force), None
    if command == M.MAV_CMD_NAV_TAKEOFF:
        return ap.takeoff(v, float(p[6]), pos), None
    if command == M.MAV_CMD_NAV_LAND:
        return ap.land(v, pos), None
    if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return ap.rtl(v, pos), None
    if command == M.MAV_CMD_NAV_LOITER_UNLIM:
        return ap.set_mode(v, LOITER, pos), None
    if command == M.MAV_CMD_DO_SET_MODE:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return Answer(DENIED, "Mode change: parameters are not numbers"), None
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Answer(UNSUPPORTED, "Mode change: only custom (ArduCopter) modes"), None
        return ap.set_mode(v, int(p[1]), pos), None
    if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return Answer(DENIED), None
        ok = sim.streams.set_interval(v, int(p[0]), float(p[1]), sim.time_s)
        return Answer(ACCEPTED if ok else UNSUPPORTED), None
    if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
        if not math.isfinite(p[0]):
            return Answer(DENIED), None
        msg_id = int(p[0])
        send(v, M.MAVLink_message_interval_message(msg_id, sim.streams.interval_us(v, msg_id)))
        return Answer(ACCEPTED), None
    if command == M.MAV_CMD_REQUEST_MESSAGE:
        if not math.isfinite(p[0]):
            return Answer(DENIED), None
        msg_id = int(p[0])
        if msg_id in STREAMED or msg_id in ON_REQUEST:
            if sim.build(msg_id, v) is None:
                return Answer(TEMPORARILY_REJECTED), None
            return Answer(ACCEPTED), msg_id
        return Answer(UNSUPPORTED), None
    if command in COMMANDS_ACK_ONLY:
        return Answer(ACCEPTED), COMMANDS_ACK_ONLY[command]
    if command == M.MAV_CMD_DO_FENCE_ENABLE:
        if p[0] not in (0.0, 1.0):
            return Answer(DENIED), None
        return ap.enable_fence(v, p[0] == 1.0), None
    if command == M.MAV_CMD_CONDITION_YAW:
        if ap.mode[v] != GUIDED or not ap.armed[v]:
            return Answer(TEMPORARILY_REJECTED), None
        if not (math.isfinite(p[0]) and math.isfinite(p[3])):
            return Answer(DENIED), None
        yaw_ned = math.radians(p[0])
        if p[3]:
            yaw_ned += float(frames.yaw_map_to_ned(ap.yaw_setpoint[v]))
        ap.yaw_setpoint[v] = float(frames.yaw_ned_to_map(yaw_ned))
        return Answer(ACCEPTED), None
    if command == M.MAV_CMD_DO_CHANGE_SPEED:
        if not (math.isfinite(p[1]) and 0 < p[1] <= 20):
            return Answer(DENIED), None
        sim.params.set(v, "WPNAV_SPEED", p[1] * 100)
        return Answer(ACCEPTED), None
    return Answer(UNSUPPORTED), None
