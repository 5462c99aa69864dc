"""Helpers for tests that run real processes: free loopback ports, small fleet files, a process
started and stopped by its PID, and a plain MAVLink ground-station client over UDP."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet.mavlink import MavLink

REPO = Path(__file__).resolve().parent.parent
M = mavlink2

# A test that flies a whole live fleet (router, sitl, bridges, gcs as real processes on a loaded
# 2-core machine) is run again once if it fails: its timing varies with the load, and one
# unlucky run out of many must not hide the rest of a CI run. pytest reports every rerun (R).
LIVE_FLIGHT = pytest.mark.flaky(reruns=1, reruns_delay=2)


def free_udp_base(count: int, stride: int = 10) -> int:
    """A base port such that ``base + stride * k`` (k < count) are all free UDP ports on loopback,
    below Linux's ephemeral range (32768 up), from which clients' own sockets are bound."""
    span = 32768 - 20000 - stride * count
    for _ in range(200):
        base = 20000 + (os.getpid() * 37 + int(time.time() * 1000)) % span
        base -= base % stride
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", base + stride * k))
                socks.append(s)
            return base
        except OSError:
            time.sleep(0.01)
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port range")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_fleet(
    path: Path, base_port: int, layers: int = 1, name: str = "test", router_port: int = 7447, extra: str = ""
) -> Path:
    """A square fleet of 4 + 1 + 4 * sum(3^l) agents on loopback ports from ``base_port``."""
    path.write_text(
        f"""
[fleet]
name = "{name}"
[mission]
boundary = [[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]
core = [0.0, 0.0]
layers = {layers}
altitude_m = 10.0
[vehicles]
mavlink_base_port = {base_port}
[zenoh]
router = "tcp/127.0.0.1:{router_port}"
{extra}
"""
    )
    return path


class Process:
    """A child process started for a test and stopped by its PID (SIGTERM, then SIGKILL)."""

    def __init__(self, args: list[str], log_path: Path, env: dict[str, str] | None = None) -> None:
        self.log_path = log_path
        self._log = log_path.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, *args],
            cwd=REPO,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env or os.environ.copy(),
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout_s)
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")


@contextlib.contextmanager
def running(args: list[str], log_path: Path, env: dict[str, str] | None = None) -> Iterator[Process]:
    proc = Process(args, log_path, env)
    try:
        yield proc
    finally:
        proc.stop()


class MavClient:
    """A ground station (system 255, component 190) talking to one vehicle over UDP."""

    def __init__(
        self, port: int, system_id: int = 255, component_id: int = 190, host: str = "127.0.0.1"
    ) -> None:
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.link = MavLink(system_id, component_id)
        self.target_system = 0
        self.inbox: list = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        self.sock.sendto(self.link.pack(msg), self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def pump(self, duration_s: float = 0.05) -> list:
        """Read what arrives for ``duration_s``; it also waits in the inbox for :meth:`wait`."""
        end = time.monotonic() + duration_s
        out = []
        while time.monotonic() < end:
            try:
                data, source = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            # only the vehicle's own port: a vehicle that still lists an earlier client on this
            # (reused) local port keeps sending it telemetry, and its heartbeat would be taken
            # for this vehicle's
            if source[:2] != self.addr:
                continue
            out.extend(self.link.feed(data))
        self.inbox.extend(out)
        del self.inbox[: max(0, len(self.inbox) - 5000)]
        return out

    def wait(
        self, kind: str, predicate: Callable | None = None, timeout_s: float = 5.0, keepalive: bool = True
    ):
        """The first message of a type (satisfying ``predicate``) not yet taken, or None."""
        end = time.monotonic() + timeout_s
        last_hb = 0.0
        while True:
            for i, msg in enumerate(self.inbox):
                if msg.get_type() == kind and (predicate is None or predicate(msg)):
                    del self.inbox[: i + 1]
                    return msg
            if time.monotonic() >= end:
                return None
            if keepalive and time.monotonic() - last_hb > 0.1:
                self.heartbeat()
                last_hb = time.monotonic()
            self.pump(0.05)

    def now(self, kind: str, timeout_s: float = 5.0):
        """The next message of a type sent after this call (current state, not backlog)."""
        self.drain()
        return self.wait(kind, timeout_s=timeout_s)

    def drain(self) -> None:
        """Forget everything received so far (the socket's backlog too)."""
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            self.sock.settimeout(0.05)
        self.inbox.clear()

    def connect(self, timeout_s: float = 10.0):
        """Send heartbeats until the vehicle's heartbeat arrives; returns it."""
        hb = self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout_s)
        if hb is None:
            raise TimeoutError(f"no heartbeat from {self.addr}")
        self.target_system = hb.get_srcSystem()
        return hb

    def command(self, command: int, *params: float, timeout_s: float = 3.0, target: int | None = None):
        """COMMAND_LONG; returns its COMMAND_ACK (or None)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        system = self.target_system if target is None else target
        self.inbox = [m for m in self.inbox if not (m.get_type() == "COMMAND_ACK" and m.command == command)]
        self.send(M.MAVLink_command_long_message(system, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s)

    def set_mode(self, mode: int):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def goto_ned(self, north: float, east: float, down: float, mask: int = 0b110111111000) -> None:
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                0,
                self.target_system,
                1,
                M.MAV_FRAME_LOCAL_NED,
                mask,
                north,
                east,
                down,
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

    def param(self, name: str, timeout_s: float = 3.0):
        self.drain()
        self.send(M.MAVLink_param_request_read_message(self.target_system, 1, name.encode(), -1))
        return self.wait("PARAM_VALUE", lambda m: _name(m.param_id) == name, timeout_s)

    def set_param(self, name: str, value: float, timeout_s: float = 3.0):
        """One PARAM_SET; the PARAM_VALUE that answers it, whatever value it shows (a refused
        value shows the old one), or None after ``timeout_s``."""
        self.drain()
        self._send_param_set(name, value)
        return self.wait("PARAM_VALUE", lambda m: _name(m.param_id) == name, timeout_s)

    def _send_param_set(self, name: str, value: float) -> None:
        self.send(
            M.MAVLink_param_set_message(self.target_system, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        )

    def set_param_confirmed(self, name: str, value: float, timeout_s: float = 30.0):
        """PARAM_SET until a PARAM_VALUE shows ``value`` (or None after ``timeout_s``): on an
        impaired link a request or its reply may be lost, and a reply that comes after the
        next request has gone still counts (a starved sitl answered that late)."""
        deadline = time.monotonic() + timeout_s
        self.drain()
        while time.monotonic() < deadline:
            self._send_param_set(name, value)
            reply = self.wait(
                "PARAM_VALUE",
                lambda m: _name(m.param_id) == name and m.param_value == pytest.approx(value),
                timeout_s=0.5,
            )
            if reply is not None:
                return reply
        return None


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode()
    return raw.split("\x00")[0]


#: A 3-D mission: a 20 m cube, one follower layer (tetrahedral zones).
CUBE_FLEET = """
[fleet]
name = "cube"
[mission]
boundary = [[-10,-10,0],[10,-10,0],[10,10,0],[-10,10,0],[-10,-10,20],[10,-10,20],[10,10,20],[-10,10,20]]
core = [0, 0, 10]
layers = 1
"""
