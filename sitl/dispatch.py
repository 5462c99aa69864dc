"""What a vehicle does with the messages its clients send: each is routed by its type to a
handler that checks it is addressed to this vehicle, acts on the simulated fleet and answers
(acks, PARAM_VALUE, MISSION_COUNT, TIMESYNC, STATUSTEXT) through a ``send`` callable, so the
handling runs without sockets.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from sitl.answers import UNSUPPORTED, Answer
from sitl.commands import execute
from sitl.counters import VehicleCounters
from sitl.params import INDEX, SPECS
from sitl.simulator import FleetSim

M = mavlink2
# one logger for the whole link, so the sitl's log reads the same whichever module writes it
log = logging.getLogger("sitl.server")

#: STATUSTEXT about refused setpoints at most this often per vehicle, seconds.
REFUSAL_TEXT_PERIOD_S = 1.0

_POS_BITS = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
_VEL_BITS = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
_ACC_BITS = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)


class Send(Protocol):
    """Sends ``msg`` from vehicle ``v`` to the client ``addr``, or to all of its clients."""

    def __call__(self, v: int, msg, addr: tuple | None = None) -> None: ...


class Dispatcher:
    """The message handling of every vehicle of a :class:`FleetSim`.

    Args:
        sim: the simulated fleet the messages act on.
        counters: each vehicle's counters (messages, commands, setpoints, foreign, refusals).
        send: where the answers go.
        start_mute: called with the vehicle's index once a PARAM_SET of SIM_LINK_MUTE is taken.
    """

    def __init__(
        self, sim: FleetSim, counters: list[VehicleCounters], send: Send, start_mute: Callable[[int], None]
    ) -> None:
        self.sim = sim
        self.counters = counters
        self.send = send
        self.start_mute = start_mute
        self._last_refusal_text = np.full(sim.n, -math.inf)

    def receive(self, v: int, msgs: list, addr: tuple) -> None:
        """Handle the messages of one datagram from ``addr`` to vehicle ``v``; a handler's error
        is counted and logged, not raised."""
        for msg in msgs:
            self.counters[v].messages += 1
            try:
                self.handle(v, msg, addr)
            except Exception:
                self.counters[v].refuse("handler error")
                log.exception("vehicle %d: error handling %s", v + 1, msg.get_type())

    def statustext(
        self, v: int, text: str, severity: int = M.MAV_SEVERITY_INFO, addr: tuple | None = None
    ) -> None:
        """Send a STATUSTEXT line (cut to its 50 characters) to ``addr`` or all clients."""
        self.send(v, M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0), addr)

    def _for_me(
        self,
        v: int,
        msg,
        system_field: str = "target_system",
        component_field: str | None = "target_component",
    ) -> bool:
        sysid = int(self.sim.system_ids[v])
        target = getattr(msg, system_field, 0)
        comp = getattr(msg, component_field, 0) if component_field else 0
        if target not in (0, sysid) or comp not in (0, 1):
            self.counters[v].foreign += 1
            return False
        return True

    def handle(self, v: int, msg, addr: tuple) -> None:
        """Route one message to the handler of its type (none: ignored)."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, v, msg, addr)

    def _heartbeat(self, v: int, msg, addr: tuple) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.sim.autopilot.gcs_heartbeat(v)

    def _ack(self, v: int, msg, command: int, answer: Answer, addr: tuple) -> None:
        ack = M.MAVLink_command_ack_message(
            command, answer.result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.send(v, ack, addr)
        if answer.text:
            self.statustext(v, answer.text, answer.severity)

    def _command(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        self.counters[v].commands += 1
        command = int(msg.command)
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            params += [float(msg.x), float(msg.y), float(msg.z)]
        else:
            params += [msg.param5, msg.param6, msg.param7]
        answer, then = execute(self.sim, v, command, params, self.send)
        self._ack(v, msg, command, answer, addr)
        if then is not None:
            reply = self.sim.build(then, v)
            if reply is not None:
                self.send(v, reply, addr)

    def _set_mode(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg, "target_system", None):
            return
        self.counters[v].commands += 1
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            answer = Answer(UNSUPPORTED, "Mode change: only custom (ArduCopter) modes")
        else:
            answer = self.sim.autopilot.set_mode(v, int(msg.custom_mode), self.sim.dynamics.pos_m[v].copy())
        # ArduPilot answers SET_MODE with the ack of MAV_CMD_DO_SET_MODE
        self._ack(v, msg, M.MAV_CMD_DO_SET_MODE, answer, addr)

    def _position_target(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        c = self.counters[v]
        c.setpoints += 1
        mask = int(msg.type_mask)
        why = ""
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            why = f"frame {msg.coordinate_frame} not supported (use MAV_FRAME_LOCAL_NED)"
        pos_bits, vel_bits = mask & _POS_BITS, mask & _VEL_BITS
        if not why and pos_bits not in (0, _POS_BITS):
            why = "position needs x, y and z together"
        if not why and vel_bits not in (0, _VEL_BITS):
            why = "velocity needs vx, vy and vz together"
        use_pos, use_vel = pos_bits == 0, vel_bits == 0
        if not why and not (use_pos or use_vel):
            why = "only position and velocity targets are supported"
        if not why:
            # plain floats: a 3-vector's numpy calls cost more than the message
            pos = frames.ned_to_map_xyz(msg.x, msg.y, msg.z) if use_pos else None
            vel = frames.ned_to_map_xyz(msg.vx, msg.vy, msg.vz) if use_vel else None
            if pos is not None and msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                pos = tuple(a + b for a, b in zip(pos, self.sim.dynamics.pos_m[v].tolist(), strict=True))
            yaw = (
                None if mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE else frames.yaw_ned_to_map_float(msg.yaw)
            )
            if yaw is not None and not math.isfinite(msg.yaw):
                yaw = math.nan
            rate = None if mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else -float(msg.yaw_rate)
            why = self.sim.autopilot.guided_target(v, pos, vel, yaw, rate)
        if why:
            c.refuse(why)
            now = self.sim.time_s
            if now - self._last_refusal_text[v] >= REFUSAL_TEXT_PERIOD_S:
                self._last_refusal_text[v] = now
                self.statustext(v, f"Setpoint refused: {why}", M.MAV_SEVERITY_WARNING, addr)

    def _param_list(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        for i in range(len(SPECS)):
            self.send(v, self.sim.params.param_value(v, i), addr)

    def _param_read(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        if msg.param_index >= 0:
            index = int(msg.param_index) if msg.param_index < len(SPECS) else None
        else:
            index = INDEX.get(_param_name(msg.param_id))
        if index is None:
            self.counters[v].refuse("unknown parameter")
            return
        self.send(v, self.sim.params.param_value(v, index), addr)

    def _param_set(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        name = _param_name(msg.param_id)
        ok, why = self.sim.params.set(v, name, float(msg.param_value))
        if name not in INDEX:
            self.counters[v].refuse("unknown parameter")
            self.statustext(v, f"Param set refused: {why}", M.MAV_SEVERITY_WARNING, addr)
            return
        if not ok:
            self.counters[v].refuse("parameter refused")
            self.statustext(v, f"Param set refused: {why}", M.MAV_SEVERITY_WARNING, addr)
        # the current value goes to everyone, changed or not, as ArduPilot does
        self.send(v, self.sim.params.param_value(v, INDEX[name]))
        if ok and name == "SIM_LINK_MUTE":
            self.start_mute(v)

    def _data_stream(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        self.sim.streams.set_stream(
            v, int(msg.req_stream_id), float(msg.req_message_rate), bool(msg.start_stop), self.sim.time_s
        )

    def _mission_list(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        self.send(
            v, M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, mtype), addr
        )

    def _timesync(self, v: int, msg, addr: tuple) -> None:
        if msg.tc1 == 0:
            now_ns = int((self.sim.boot_unix_s + self.sim.time_s) * 1e9)
            self.send(v, M.MAVLink_timesync_message(now_ns, msg.ts1), addr)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


_HANDLERS = {
    "HEARTBEAT": Dispatcher._heartbeat,
    "COMMAND_LONG": Dispatcher._command,
    "COMMAND_INT": Dispatcher._command,
    "SET_MODE": Dispatcher._set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": Dispatcher._position_target,
    "PARAM_REQUEST_LIST": Dispatcher._param_list,
    "PARAM_REQUEST_READ": Dispatcher._param_read,
    "PARAM_SET": Dispatcher._param_set,
    "REQUEST_DATA_STREAM": Dispatcher._data_stream,
    "MISSION_REQUEST_LIST": Dispatcher._mission_list,
    "TIMESYNC": Dispatcher._timesync,
}
