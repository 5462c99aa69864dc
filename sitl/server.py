"""The fleet's MAVLink endpoints: one UDP socket per vehicle on its own port, read and written
between physics steps.

This module owns the sockets and wires the rest of a vehicle's link together: who its clients
are (:mod:`sitl.clients`), the SIM_LINK_* faults on the wire (:mod:`sitl.linkfaults`) and what
it does with each message (:mod:`sitl.dispatch`). Every byte on the wire goes through
pymavlink's generated codec (:mod:`fleet.mavlink`).
"""

from __future__ import annotations

import resource
import selectors
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet.mavlink import MavLink
from sitl.clients import CLIENT_EXPIRY_S, CLIENT_REPLACE_S, MAX_CLIENTS, ClientTable
from sitl.counters import VehicleCounters
from sitl.dispatch import Dispatcher
from sitl.linkfaults import LinkFaults
from sitl.simulator import FleetSim

__all__ = [
    "CLIENT_EXPIRY_S",
    "CLIENT_REPLACE_S",
    "MAX_CLIENTS",
    "READ_BURST",
    "VehicleCounters",
    "VehicleServer",
    "raise_fd_limit",
]

M = mavlink2

#: Datagrams read from one socket per poll, so one flooded vehicle cannot starve the rest.
READ_BURST = 64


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

    Attributes:
        clients: per vehicle, each client's address and when it was last heard (the table's).
        counters: per vehicle, what it received, dropped and refused.
        links: per vehicle, its MAVLink codec (and its signing).
    """

    def __init__(self, sim: FleetSim, signing_keys: list[bytes] | None = None) -> None:
        self.sim = sim
        n = sim.n
        raise_fd_limit(n)
        self.selector = selectors.DefaultSelector()
        self.sockets: list[socket.socket] = []
        self.links: list[MavLink] = []
        self.counters = [VehicleCounters() for _ in range(n)]
        agent_ids = [vehicle.agent_id for vehicle in sim.fleet.vehicles]
        self.table = ClientTable(agent_ids, self.counters)
        self.clients = self.table.clients
        self.faults = LinkFaults(sim.params, agent_ids, self.counters)
        self.dispatcher = Dispatcher(sim, self.counters, self.send, self.faults.start_mute)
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
        """Close every vehicle's socket."""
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
        if self.faults.next_release_s() is not None:
            self.faults.release(self._deliver)
            due_s = self.faults.next_release_s()
            if due_s is not None:
                timeout_s = min(timeout_s, max(0.0, due_s - time.monotonic()))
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
                if self.faults.take(v, data, addr, incoming=True):
                    continue
                self._datagram(v, data, addr)
        return count

    def _deliver(self, v: int, data: bytes, addr: tuple, incoming: bool) -> None:
        """A datagram the fault injection held back, now due: handled, or sent as it is."""
        if incoming:
            self._datagram(v, data, addr)
        else:
            try:
                self.sockets[v].sendto(data, addr)
            except OSError:
                pass

    def _datagram(self, v: int, data: bytes, addr: tuple) -> None:
        msgs = self.links[v].feed(data)
        if not msgs:
            return
        if not self.table.admit(v, addr):
            return
        self.dispatcher.receive(v, msgs, addr)

    def send(self, v: int, msg, addr: tuple | None = None) -> None:
        """Send a message to one client, or to all of a vehicle's clients."""
        targets = [addr] if addr is not None else list(self.clients[v])
        if not targets:
            return
        data = self.links[v].pack(msg)
        sock = self.sockets[v]
        for a in targets:
            if self.faults.take(v, data, a, incoming=False):
                continue
            try:
                sock.sendto(data, a)
            except OSError:
                pass  # a full buffer or a vanished client: telemetry is best effort

    def statustext(
        self, v: int, text: str, severity: int = M.MAV_SEVERITY_INFO, addr: tuple | None = None
    ) -> None:
        """Send a STATUSTEXT line to one client, or to all of a vehicle's clients."""
        self.dispatcher.statustext(v, text, severity, addr)

    def expire_clients(self) -> None:
        """Forget the clients silent for longer than :data:`~sitl.clients.CLIENT_EXPIRY_S`."""
        self.table.expire()

    def telemetry(self) -> int:
        """Send every stream that is due. Returns messages sent."""
        sim = self.sim
        sent = 0
        for msg_id, vehicles in sim.streams.due(sim.time_s, np.flatnonzero(self.table.has_clients)):
            for v in vehicles:
                msg = sim.build(msg_id, int(v))
                if msg is not None:
                    self.send(int(v), msg)
                    sent += 1
        for v, severity, text in sim.autopilot.drain_events():
            self.statustext(v, text, severity)
        return sent
