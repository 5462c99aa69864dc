"""The fleet's MAVLink endpoints: one UDP socket per vehicle on its own port, and what each
vehicle answers.

Any address that sends a valid message of a known type to a vehicle's port becomes one of its
clients and gets its telemetry; several clients at once are fine (a bridge, the gcs, MAVProxy).
Every byte on the wire goes through pymavlink's generated codec (:mod:`fleet.mavlink`).
"""

from __future__ import annotations

import heapq
import logging
import math
import resource
import selectors
import socket
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from fleet.mavlink import MavLink
from sitl import autopilot as ap_mod
from sitl.autopilot import Answer
from sitl.params import INDEX, SPECS
from sitl.simulator import FleetSim
from sitl.telemetry import ON_REQUEST, STREAMED

M = mavlink2
log = logging.getLogger(__name__)

#: A client not heard from for this long stops getting telemetry, seconds (wall clock).
CLIENT_EXPIRY_S = 60.0
#: At most this many clients per vehicle (a flood of spoofed sources cannot multiply traffic).
MAX_CLIENTS = 8
#: With every place taken, a new client takes the place of the one heard from least recently if
#: that one has been silent this long (seconds: several of a ground station's 1 Hz heartbeats);
#: otherwise the newcomer is refused. Short-lived tools come and go; live ones are never pushed out.
CLIENT_REPLACE_S = 5.0
#: Datagrams read from one socket per poll, so one flooded vehicle cannot starve the rest.
READ_BURST = 64
#: STATUSTEXT about refused setpoints at most this often per vehicle, seconds.
REFUSAL_TEXT_PERIOD_S = 1.0

_COMMANDS_ACK_ONLY = {
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION,
}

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


@dataclass
class VehicleCounters:
    """What one vehicle received, and what it dropped or refused."""

    messages: int = 0
    commands: int = 0
    setpoints: int = 0
    foreign: int = 0
    refused: int = 0
    impaired: int = 0  # datagrams dropped by the SIM_LINK_* fault injection
    refusals: dict[str, int] = field(default_factory=dict)

    def refuse(self, why: str) -> None:
        self.refused += 1
        self.refusals[why] = self.refusals.get(why, 0) + 1


def raise_fd_limit(needed: int) -> None:
    """Raise the open-file limit to fit ``needed`` sockets (a fleet of 1,000+ vehicles)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = needed + 64
    if soft < want:
        resource.setrlimit(
            resource.RLIMIT_NOFILE, (min(want, hard) if hard != resource.RLIM_INFINITY else want, hard)
        )


class VehicleServer:
    """UDP endpoints and MAVLink behaviour of every vehicle of a :class:`FleetSim`.

    Args:
        sim: the simulated fleet.
        signing_keys: per-vehicle 32-byte MAVLink 2 signing keys (None: unsigned links).
    """

    def __init__(self, sim: FleetSim, signing_keys: list[bytes] | None = None) -> None:
        self.sim = sim
        n = sim.n
        raise_fd_limit(n)
        self.selector = selectors.DefaultSelector()
        self.sockets: list[socket.socket] = []
        self.links: list[MavLink] = []
        self.clients: list[dict[tuple, float]] = [{} for _ in range(n)]
        self.counters = [VehicleCounters() for _ in range(n)]
        self._last_refusal_text = np.full(n, -math.inf)
        self._has_clients = np.zeros(n, dtype=bool)
        # SIM_LINK_*: a vehicle muted until (wall monotonic), datagram counts, delayed datagrams
        self._mute_until = np.zeros(n)
        # random, not every k-th in turn: a fixed cycle can lock onto periodic traffic and drop
        # the same reply every time (seen with PARAM_VALUE); seeded, so a run repeats
        self._drop_rng = np.random.default_rng(20261213)
        self._delayed: list[tuple[float, int, int, bytes, tuple, bool]] = []
        self._delayed_seq = 0
        for v, vehicle in enumerate(sim.fleet.vehicles):
            sock = socket.socket(
                socket.AF_INET6 if ":" in vehicle.host else socket.AF_INET, socket.SOCK_DGRAM
            )
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            try:
                sock.bind((vehicle.host, vehicle.port))
            except OSError as exc:
                self.close()
                raise OSError(
                    f"vehicle {vehicle.agent_id}: cannot listen on {vehicle.host}:{vehicle.port} ({exc.strerror})"
                ) from None
            sock.setblocking(False)
            self.selector.register(sock, selectors.EVENT_READ, v)
            self.sockets.append(sock)
            key = signing_keys[v] if signing_keys else None
            self.links.append(MavLink(int(sim.system_ids[v]), 1, key))

    def close(self) -> None:
        for sock in self.sockets:
            try:
                self.selector.unregister(sock)
            except (KeyError, ValueError):
                pass
            sock.close()
        self.sockets = []
        self.selector.close()

    # ------------------------------------------------------------------------------- I/O

    def poll(self, timeout_s: float) -> int:
        """Read and handle what arrived, waiting up to ``timeout_s``. Returns datagrams read."""
        count = 0
        if self._delayed:
            self._release_delayed()
            if self._delayed:
                timeout_s = min(timeout_s, max(0.0, self._delayed[0][0] - time.monotonic()))
        for key, _ in self.selector.select(max(timeout_s, 0.0)):
            v = key.data
            sock = key.fileobj
            for _ in range(READ_BURST):
                try:
                    data, addr = sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break  # e.g. ICMP errors of a vanished client
                count += 1
                if self._impair(v, data, addr, incoming=True):
                    continue
                self._datagram(v, data, addr)
        return count

    # ------------------------------------------------------------------ fault injection

    def _impair(self, v: int, data: bytes, addr: tuple, incoming: bool) -> bool:
        """Apply the vehicle's SIM_LINK_* faults to one datagram; True if it is taken (dropped,
        or held back to be delivered later)."""
        params = self.sim.params
        now = time.monotonic()
        if self._mute_until[v] > 0.0:
            if now < self._mute_until[v]:
                self.counters[v].impaired += 1
                return True
            self._mute_until[v] = 0.0
            params.set(v, "SIM_LINK_MUTE", 0.0)
            log.info("vehicle %d: link back after SIM_LINK_MUTE", self.sim.fleet.vehicles[v].agent_id)
        drop = int(params.value(v, "SIM_LINK_DROP"))
        if drop > 0:
            if self._drop_rng.random() * drop < 1.0:
                self.counters[v].impaired += 1
                return True
        delay_ms = params.value(v, "SIM_LINK_DELAY")
        if delay_ms > 0:
            self._delayed_seq += 1
            heapq.heappush(self._delayed, (now + delay_ms / 1e3, self._delayed_seq, v, data, addr, incoming))
            return True
        return False

    def _release_delayed(self) -> None:
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            _, _, v, data, addr, incoming = heapq.heappop(self._delayed)
            if incoming:
                self._datagram(v, data, addr)
            else:
                try:
                    self.sockets[v].sendto(data, addr)
                except OSError:
                    pass

    def _start_mute(self, v: int) -> None:
        seconds = self.sim.params.value(v, "SIM_LINK_MUTE")
        if seconds > 0:
            speedup = self.sim.params.value(v, "SIM_SPEEDUP")
            self._mute_until[v] = time.monotonic() + seconds / speedup
            log.info(
                "vehicle %d: SIM_LINK_MUTE: silent for %.1f s", self.sim.fleet.vehicles[v].agent_id, seconds
            )

    def _datagram(self, v: int, data: bytes, addr: tuple) -> None:
        msgs = self.links[v].feed(data)
        if not msgs:
            return
        clients = self.clients[v]
        now = time.monotonic()
        agent_id = self.sim.fleet.vehicles[v].agent_id
        if addr not in clients:
            if len(clients) >= MAX_CLIENTS:
                quiet = min(clients, key=clients.__getitem__)
                if now - clients[quiet] < CLIENT_REPLACE_S:
                    # neither obeyed nor answered: an unanswered command would be worse
                    self.counters[v].refuse("too many clients")
                    if self.counters[v].refusals["too many clients"] == 1:
                        log.warning(
                            "vehicle %d: client %s:%s refused: %d clients heard within %.0f s",
                            agent_id,
                            addr[0],
                            addr[1],
                            MAX_CLIENTS,
                            CLIENT_REPLACE_S,
                        )
                    return
                del clients[quiet]
                log.info("vehicle %d: client %s:%s replaced (silent)", agent_id, quiet[0], quiet[1])
            log.info("vehicle %d: new client %s:%s", agent_id, addr[0], addr[1])
        clients[addr] = now
        self._has_clients[v] = True
        for msg in msgs:
            self.counters[v].messages += 1
            try:
                self._handle(v, msg, addr)
            except Exception:
                self.counters[v].refuse("handler error")
                log.exception("vehicle %d: error handling %s", v + 1, msg.get_type())

    def send(self, v: int, msg, addr: tuple | None = None) -> None:
        """Send a message to one client, or to all of a vehicle's clients."""
        targets = [addr] if addr is not None else list(self.clients[v])
        if not targets:
            return
        data = self.links[v].pack(msg)
        sock = self.sockets[v]
        for a in targets:
            if self._impair(v, data, a, incoming=False):
                continue
            try:
                sock.sendto(data, a)
            except OSError:
                pass  # a full buffer or a vanished client: telemetry is best effort

    def statustext(
        self, v: int, text: str, severity: int = M.MAV_SEVERITY_INFO, addr: tuple | None = None
    ) -> None:
        self.send(v, M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0), addr)

    def expire_clients(self) -> None:
        now = time.monotonic()
        for v, clients in enumerate(self.clients):
            for addr in [a for a, t in clients.items() if now - t > CLIENT_EXPIRY_S]:
                del clients[addr]
                log.info("vehicle %d: client %s:%s expired", v + 1, addr[0], addr[1])
            self._has_clients[v] = bool(clients)

    def telemetry(self) -> int:
        """Send every stream that is due. Returns messages sent."""
        sim = self.sim
        sent = 0
        for msg_id, vehicles in sim.streams.due(sim.time_s, np.flatnonzero(self._has_clients)):
            for v in vehicles:
                msg = sim.build(msg_id, int(v))
                if msg is not None:
                    self.send(int(v), msg)
                    sent += 1
        for v, severity, text in sim.autopilot.drain_events():
            self.statustext(v, text, severity)
        return sent

    # --------------------------------------------------------------------------- handling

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

    def _handle(self, v: int, msg, addr: tuple) -> None:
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
        answer, then = self._execute(v, command, params)
        self._ack(v, msg, command, answer, addr)
        if then is not None:
            reply = self.sim.build(then, v)
            if reply is not None:
                self.send(v, reply, addr)

    def _execute(self, v: int, command: int, p: list[float]) -> tuple[Answer, int | None]:
        """Run one command: its answer, and a message to send after the ack (or None)."""
        sim = self.sim
        ap = sim.autopilot
        pos = sim.dynamics.pos_m[v].copy()
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                return Answer(ap_mod.DENIED, "Arm: param1 must be 0 or 1"), None
            force = p[1] == ap_mod.FORCE_DISARM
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
            return ap.set_mode(v, ap_mod.LOITER, pos), None
        if command == M.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return Answer(ap_mod.DENIED, "Mode change: parameters are not numbers"), None
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Answer(ap_mod.UNSUPPORTED, "Mode change: only custom (ArduCopter) modes"), None
            return ap.set_mode(v, int(p[1]), pos), None
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return Answer(ap_mod.DENIED), None
            ok = sim.streams.set_interval(v, int(p[0]), float(p[1]), sim.time_s)
            return Answer(ap_mod.ACCEPTED if ok else ap_mod.UNSUPPORTED), None
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not math.isfinite(p[0]):
                return Answer(ap_mod.DENIED), None
            msg_id = int(p[0])
            self.send(v, M.MAVLink_message_interval_message(msg_id, sim.streams.interval_us(v, msg_id)))
            return Answer(ap_mod.ACCEPTED), None
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return Answer(ap_mod.DENIED), None
            msg_id = int(p[0])
            if msg_id in STREAMED or msg_id in ON_REQUEST:
                if sim.build(msg_id, v) is None:
                    return Answer(ap_mod.TEMPORARILY_REJECTED), None
                return Answer(ap_mod.ACCEPTED), msg_id
            return Answer(ap_mod.UNSUPPORTED), None
        if command in _COMMANDS_ACK_ONLY:
            return Answer(ap_mod.ACCEPTED), _COMMANDS_ACK_ONLY[command]
        if command == M.MAV_CMD_DO_FENCE_ENABLE:
            if p[0] not in (0.0, 1.0):
                return Answer(ap_mod.DENIED), None
            return ap.enable_fence(v, p[0] == 1.0), None
        if command == M.MAV_CMD_CONDITION_YAW:
            if ap.mode[v] != ap_mod.GUIDED or not ap.armed[v]:
                return Answer(ap_mod.TEMPORARILY_REJECTED), None
            if not (math.isfinite(p[0]) and math.isfinite(p[3])):
                return Answer(ap_mod.DENIED), None
            yaw_ned = math.radians(p[0])
            if p[3]:
                yaw_ned += float(frames.yaw_map_to_ned(ap.yaw_setpoint[v]))
            ap.yaw_setpoint[v] = float(frames.yaw_ned_to_map(yaw_ned))
            return Answer(ap_mod.ACCEPTED), None
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[1]) and 0 < p[1] <= 20):
                return Answer(ap_mod.DENIED), None
            sim.params.set(v, "WPNAV_SPEED", p[1] * 100)
            return Answer(ap_mod.ACCEPTED), None
        return Answer(ap_mod.UNSUPPORTED), None

    def _set_mode(self, v: int, msg, addr: tuple) -> None:
        if not self._for_me(v, msg, "target_system", None):
            return
        self.counters[v].commands += 1
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            answer = Answer(ap_mod.UNSUPPORTED, "Mode change: only custom (ArduCopter) modes")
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
            pos = frames.ned_to_map(np.array([msg.x, msg.y, msg.z], dtype=float)) if use_pos else None
            vel = frames.ned_to_map(np.array([msg.vx, msg.vy, msg.vz], dtype=float)) if use_vel else None
            if pos is not None and msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                pos = pos + self.sim.dynamics.pos_m[v]
            yaw = (
                None
                if mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                else float(frames.yaw_ned_to_map(msg.yaw))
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
            self._start_mute(v)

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
    "HEARTBEAT": VehicleServer._heartbeat,
    "COMMAND_LONG": VehicleServer._command,
    "COMMAND_INT": VehicleServer._command,
    "SET_MODE": VehicleServer._set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": VehicleServer._position_target,
    "PARAM_REQUEST_LIST": VehicleServer._param_list,
    "PARAM_REQUEST_READ": VehicleServer._param_read,
    "PARAM_SET": VehicleServer._param_set,
    "REQUEST_DATA_STREAM": VehicleServer._data_stream,
    "MISSION_REQUEST_LIST": VehicleServer._mission_list,
    "TIMESYNC": VehicleServer._timesync,
}
