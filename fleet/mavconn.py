"""MAVLink connections by pymavlink-style URL, on our own sockets and the sans-IO link.

Supported, as pymavlink spells them: ``udpout:HOST:PORT`` (send to a vehicle that listens, as
the sitl's), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (listen; answer the last sender, as a
companion computer on a real ArduCopter's telemetry port), ``tcp:HOST:PORT`` (connect, as to
ArduPilot SITL's 5760), and a serial device ``/dev/ttyX[,BAUD]`` or ``serial:/dev/ttyX:BAUD``
(pyserial). Every connection exposes ``fileno()`` for a selector and never blocks.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from fleet.errors import FleetError
from fleet.mavlink import MavLink


class MavlinkUrlError(FleetError):
    """A MAVLink URL that cannot be used."""


@dataclass(frozen=True)
class Endpoint:
    kind: str  # "udpout", "udpin", "tcp", "serial"
    host: str
    port: int
    device: str = ""
    baud: int = 57600


def parse_url(url: str) -> Endpoint:
    """Parse a pymavlink-style connection URL.

    Raises:
        MavlinkUrlError: naming what is wrong.
    """
    text = url.strip()
    if text.startswith("/dev/") or text.startswith("serial:") or text.upper().startswith("COM"):
        body = text[len("serial:") :] if text.startswith("serial:") else text
        for sep in (",", ":"):
            if sep in body and body.rsplit(sep, 1)[1].isdigit():
                device, baud = body.rsplit(sep, 1)
                return Endpoint("serial", "", 0, device, int(baud))
        return Endpoint("serial", "", 0, body)
    kind, _, rest = text.partition(":")
    kind = {"udp": "udpin"}.get(kind, kind)
    if kind not in ("udpout", "udpin", "tcp"):
        raise MavlinkUrlError(
            f"{url!r}: use udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or /dev/ttyX[,BAUD]"
        )
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise MavlinkUrlError(f"{url!r}: expected {kind}:HOST:PORT")
    return Endpoint(kind, host, int(port))


class MavConnection:
    """One MAVLink connection: a socket (or serial port) and a :class:`MavLink` codec.

    Args:
        url: where (see :func:`parse_url`).
        system_id, component_id: this end's ids.
        signing_key: a 32-byte MAVLink 2 signing key, or None.
    """

    def __init__(
        self,
        url: str,
        system_id: int,
        component_id: int,
        signing_key: bytes | None = None,
        wanted: frozenset[int] | None = None,
    ) -> None:
        self.url = url
        self.wanted = wanted
        self.endpoint = parse_url(url)
        self.link = MavLink(system_id, component_id, signing_key)
        self._peer: tuple | None = None
        self._serial = None
        self._tcp_buffer = b""
        ep = self.endpoint
        if ep.kind == "serial":
            try:
                import serial  # pyserial, only for real vehicles
            except ImportError as exc:
                raise MavlinkUrlError(
                    f"{url!r}: a serial link needs pyserial (pip install pyserial)"
                ) from exc
            self._serial = serial.Serial(ep.device, ep.baud, timeout=0)
            self.sock = None
            return
        family = socket.AF_INET6 if ":" in ep.host else socket.AF_INET
        if ep.kind == "tcp":
            self.sock = socket.create_connection((ep.host, ep.port), timeout=5.0)
            self.sock.setblocking(False)
            return
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if ep.kind == "udpin":
            self.sock.bind((ep.host, ep.port))
        else:
            self.sock.bind(
                ("::1" if family == socket.AF_INET6 else "127.0.0.1", 0)
                if ep.host in ("127.0.0.1", "localhost", "::1")
                else ("", 0)
            )
            try:
                self._peer = socket.getaddrinfo(ep.host, ep.port, family, socket.SOCK_DGRAM)[0][4]
            except OSError as exc:
                raise MavlinkUrlError(f"{url!r}: cannot resolve {ep.host!r}: {exc}") from exc
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self._serial.fileno() if self._serial is not None else self.sock.fileno()

    def send(self, msg) -> bool:
        """Send one message; False when there is nobody to send to yet (udpin) or the OS
        refused (buffer full, network down)."""
        data = self.link.pack(msg)
        try:
            if self._serial is not None:
                self._serial.write(data)
            elif self.endpoint.kind == "tcp":
                self.sock.send(data)
            elif self._peer is not None:
                self.sock.sendto(data, self._peer)
            else:
                return False
        except OSError:
            return False
        return True

    def receive(self, max_datagrams: int = 512) -> list:
        """Everything that has arrived, parsed (non-blocking)."""
        out: list = []
        if self._serial is not None:
            data = self._serial.read(4096)
            return self.link.feed(data, stream=True) if data else out
        for _ in range(max_datagrams):
            try:
                if self.endpoint.kind == "tcp":
                    data = self.sock.recv(65535)
                    if not data:
                        break
                    out.extend(self.link.feed(data, stream=True))
                    continue
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # ICMP port unreachable while the vehicle is not up yet
            if self.endpoint.kind == "udpin":
                self._peer = addr
            elif addr[:2] != self._peer[:2]:
                # only the vehicle's own address: another vehicle that still lists an earlier
                # client on this (reused) local port sends it telemetry, and with more than
                # 255 vehicles system ids repeat, so the id alone cannot tell them apart
                self.link.stats.foreign += 1
                continue
            out.extend(self.link.feed(data, wanted=self.wanted))
        return out

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()
        elif self.sock is not None:
            self.sock.close()
