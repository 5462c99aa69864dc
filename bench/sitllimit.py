"""The client side of ``bench.bench_sitl``: the ground-station clients that fly every vehicle
(targets at 10 Hz, positions read at 10 Hz), and the limit the sitl is compared with: the least
a sitl must do per vehicle, measured in this process."""

from __future__ import annotations

import selectors
import socket
import struct
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bench.benchutil import progress
from fleet.fleetfile import load
from fleet.mavlink import MavLink
from sitl.dynamics import QuadrotorFleet14
from sitl.simulator import FleetSim

M = mavlink2
#: the sitl's physics rate (sitl.cli --rate-hz default)
RATE_HZ = 100
TAKEOFF_M = 5.0
CIRCLE_M = 2.0
#: positions on the circle: one turn in CIRCLE_POINTS / 10 Hz = 10 s (1.3 m/s)
CIRCLE_POINTS = 100
GUIDED = 4
_LPN = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_LPN_FMT = struct.Struct("<I6f")
_HEARTBEAT = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def circle(link: MavLink, north: float, east: float, down: float) -> list[bytes]:
    """A slow circle of CIRCLE_M around a point, one pre-packed position target per 10 Hz tick."""
    out = []
    for a in np.linspace(0.0, 2 * np.pi, CIRCLE_POINTS, endpoint=False):
        x, y = north + CIRCLE_M * float(np.cos(a)), east + CIRCLE_M * float(np.sin(a))
        msg = M.MAVLink_set_position_target_local_ned_message(
            0, 0, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, x, y, down, 0, 0, 0, 0, 0, 0, 0, 0
        )
        out.append(link.pack(msg))
    return out


class Clients:
    """One UDP ground-station client per vehicle, all in this process on one selector.

    Heartbeats at 1 Hz and, once :meth:`fly` has armed them, a 10 Hz position target each
    (pre-packed, a slow circle around the hover point); LOCAL_POSITION_NED is read by a
    struct fast path (no pymavlink parse), anything else through :class:`MavLink`.
    """

    def __init__(self, base_port: int, count: int) -> None:
        self.sel = selectors.DefaultSelector()
        self.socks = []
        self.links = []
        self.n = count
        self.counts = np.zeros(count, dtype=np.int64)
        self.boot_ms = np.zeros(count, dtype=np.int64)
        self.ned = np.full((count, 3), np.nan)
        self.acks: dict[int, float] = {}
        self.results: dict[tuple[int, int], int] = {}
        self.targets: list[list[bytes]] | None = None
        self.tick = 0
        self.targets_sent = 0
        self._next_tick = 0.0
        self._last_hb = 0.0
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sel.register(s, selectors.EVENT_READ, k)
            self.socks.append((s, ("127.0.0.1", base_port + k)))
            self.links.append(MavLink(255, 190))
        self._hb = [link.pack(_HEARTBEAT) for link in self.links]

    def send(self, k: int, msg) -> None:
        s, addr = self.socks[k]
        s.sendto(self.links[k].pack(msg), addr)

    def heartbeat_all(self) -> None:
        for (s, addr), data in zip(self.socks, self._hb, strict=True):
            s.sendto(data, addr)

    def command_all(self, command: int, *params: float, who: list[int] | None = None) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for k in range(self.n) if who is None else who:
            self.results.pop((k, command), None)
            self.send(k, M.MAVLink_command_long_message(0, 1, command, 0, *p))

    def request_lpn(self, rate_hz: float) -> list[int]:
        """LOCAL_POSITION_NED at ``rate_hz`` from every vehicle, asked again until accepted (a
        request sent while a loaded machine still starts the sitl is lost); those that refused."""
        return self.command_until_accepted(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 1e6 / rate_hz)

    def command_until_accepted(self, command: int, *params: float, tries: int = 4) -> list[int]:
        """Send a COMMAND_LONG to every vehicle until accepted; returns those that never did."""
        todo = list(range(self.n))
        for _ in range(tries):
            self.command_all(command, *params, who=todo)
            end = time.monotonic() + 2.0 + self.n / 1000
            while time.monotonic() < end and any((k, command) not in self.results for k in todo):
                self.pump(0.05)
            todo = [k for k in todo if self.results.get((k, command)) != M.MAV_RESULT_ACCEPTED]
            if not todo:
                break
            self.pump(0.3)
        return todo

    def fly(self, altitude_m: float, timeout_s: float) -> int:
        """GUIDED, arm, take off; then 10 Hz position targets (on the ground for any that did
        not take off). Returns how many are flying."""
        self.pump(1.0)
        for command, params in (
            (M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)),
            (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
            (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, altitude_m)),
        ):
            failed = self.command_until_accepted(command, *params)
            if failed:
                progress(f"  {len(failed)} vehicles refused command {command}")
        spawn = self.ned.copy()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not (self.ned[:, 2] < -(altitude_m - 0.5)).all():
            self.pump(0.2)
        flying = self.ned[:, 2] < -(altitude_m - 0.5)
        spawn = np.where(np.isnan(spawn), self.ned, spawn)
        self.targets = [
            circle(self.links[k], float(spawn[k, 0]), float(spawn[k, 1]), -altitude_m if flying[k] else 0.0)
            for k in range(self.n)
        ]
        return int(flying.sum())

    def _send_targets(self) -> None:
        i = self.tick % CIRCLE_POINTS
        self.tick += 1
        for (s, addr), datagrams in zip(self.socks, self.targets, strict=True):
            s.sendto(datagrams[i], addr)
        self.targets_sent += self.n

    def _read(self, k: int, data: bytes) -> None:
        # one unsigned MAVLink 2 LOCAL_POSITION_NED per datagram: read it without a parse
        if (
            len(data) >= 12
            and data[0] == 0xFD
            and data[2] == 0
            and len(data) == data[1] + 12
            and data[7] == _LPN
            and data[8] == 0
            and data[9] == 0
        ):
            payload = data[10:-2].ljust(28, b"\0")
            t, x, y, z, _, _, _ = _LPN_FMT.unpack(payload)
            self.counts[k] += 1
            if t > self.boot_ms[k]:
                self.boot_ms[k] = t
            self.ned[k] = (x, y, z)
            return
        for msg in self.links[k].feed(data):
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                self.counts[k] += 1
                self.boot_ms[k] = max(self.boot_ms[k], msg.time_boot_ms)
                self.ned[k] = (msg.x, msg.y, msg.z)
            elif kind == "COMMAND_ACK":
                self.results[(k, msg.command)] = msg.result
                if msg.command == M.MAV_CMD_REQUEST_MESSAGE:
                    self.acks[k] = time.perf_counter()

    def pump(self, duration_s: float) -> None:
        now = time.monotonic()
        end = now + duration_s
        while now < end:
            if now - self._last_hb > 1.0:
                self.heartbeat_all()
                self._last_hb = now
            timeout = min(0.05, end - now)
            if self.targets is not None:
                if now >= self._next_tick:
                    self._send_targets()
                    # keep 10 Hz on average, but never send a burst to catch up
                    self._next_tick = max(self._next_tick + 0.1, now + 0.05)
                timeout = min(timeout, self._next_tick - now)
            for key, _ in self.sel.select(max(timeout, 0.0)):
                k = key.data
                s = key.fileobj
                while True:
                    try:
                        data = s.recv(65535)
                    except BlockingIOError:
                        break
                    self._read(k, data)
            now = time.monotonic()

    def close(self) -> None:
        for s, _ in self.socks:
            s.close()
        self.sel.close()


def bench_limit(fleet_path: Path, sim_s: float = 3.0) -> float:
    """The limit: CPU per vehicle-second (µs) of the least a sitl must do per vehicle.

    One UDP socket per vehicle; per simulated second each reads and parses (pymavlink) 10
    SET_POSITION_TARGET_LOCAL_NED and 1 HEARTBEAT (sent beforehand, not timed), takes the
    target; all vehicles step the sitl's own vectorized quad14 physics at 100 Hz; each packs
    (pymavlink) and sends 10 LOCAL_POSITION_NED to a sink socket. Nothing else: no modes,
    autopilot, battery, streams, parameters or client table.
    """
    fleet = load(fleet_path)
    sim = FleetSim(fleet, "quad14", RATE_HZ)
    n = sim.n
    dyn = QuadrotorFleet14(n, sim.airframe, sim.gains_k)
    hover = sim.spawn_m.copy()
    hover[:, 2] = TAKEOFF_M
    dyn.reset(np.arange(n), hover, np.zeros(n))
    setpoint = hover.copy()
    zero_vel, yaw, active = np.zeros((n, 3)), np.zeros(n), np.ones(n, dtype=bool)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink_addr = sink.getsockname()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client = MavLink(255, 190)
    ticks = round(sim_s * 10)
    socks, parsers = [], []
    hb = client.pack(_HEARTBEAT)
    for k in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        socks.append(s)
        parsers.append(mavlink2.MAVLink(None, srcSystem=int(sim.system_ids[k]), srcComponent=1))
        north, east = float(hover[k, 1]), float(hover[k, 0])
        targets = circle(client, north, east, -TAKEOFF_M)
        addr = s.getsockname()
        for t in range(ticks):
            if t % 10 == 0:
                sender.sendto(hb, addr)
            sender.sendto(targets[t % CIRCLE_POINTS], addr)
    steps = RATE_HZ // 10
    dt = 1.0 / RATE_HZ
    cpu0 = time.process_time()
    for t in range(ticks):
        for k in range(n):
            s, mav = socks[k], parsers[k]
            for _ in range(2 if t % 10 == 0 else 1):
                try:
                    data = s.recv(65535)
                except BlockingIOError:
                    break
                for msg in mav.parse_buffer(data) or ():
                    if msg.get_msgId() == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                        setpoint[k] = (msg.y, msg.x, -msg.z)
        for _ in range(steps):
            dyn.step(dt, setpoint, zero_vel, yaw, active)
        pos, vel = dyn.pos_m.tolist(), dyn.vel_m_s.tolist()
        ms = t * 100
        for k in range(n):
            p, v, mav = pos[k], vel[k], parsers[k]
            msg = M.MAVLink_local_position_ned_message(ms, p[1], p[0], -p[2], v[1], v[0], -v[2])
            socks[k].sendto(msg.pack(mav), sink_addr)
    cpu = time.process_time() - cpu0
    for s in (*socks, sink, sender):
        s.close()
    return 1e6 * cpu / (n * ticks / 10)
