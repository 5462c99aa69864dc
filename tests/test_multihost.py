"""A fleet across hosts: Linux network namespaces joined by veth links to one switch, each
namespace a host with its own address, running the deploy/ configurations a real deployment
uses — the ground router and the gcs on ``ground``, the sitl on ``sim``, and on each of two
companion-computer hosts a host router joined to the ground router with its group of bridges
as loopback clients. The default 57-agent mission flies to the same plan as on one machine.

Needs root (``ip netns``); CI runs as root. The addresses are private to the namespaces
(10.231.x.x on a switch no physical interface is part of): nothing leaves the machine.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support import LIVE_FLIGHT, REPO, Process

from covernet.planning import plan
from fleet.fleetfile import load

pytestmark = [
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None,
        reason="needs root and iproute2 for network namespaces",
    ),
    LIVE_FLIGHT,
]

SUBNET = "10.231.{}.{}"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=20)


class Hosts:
    """Namespaces ``<tag>-<name>`` on a Linux bridge in ``<tag>-sw``, removed on close."""

    def __init__(self, names: list[str]) -> None:
        self.tag = f"cv{os.getpid() % 10000}"
        self.net = (os.getpid() % 200) + 20
        self.switch = f"{self.tag}-sw"
        self.names = names
        self.addr: dict[str, str] = {}
        _ip("netns", "add", self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for k, name in enumerate(names, start=1):
            ns = self.ns(name)
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            host_end, switch_end = f"{self.tag}h{k}", f"{self.tag}s{k}"
            _ip("link", "add", host_end, "type", "veth", "peer", "name", switch_end)
            _ip("link", "set", host_end, "netns", ns)
            _ip("link", "set", switch_end, "netns", self.switch)
            _ip("-n", self.switch, "link", "set", switch_end, "master", "br0")
            _ip("-n", self.switch, "link", "set", switch_end, "up")
            self.addr[name] = SUBNET.format(self.net, k)
            _ip("-n", ns, "addr", "add", f"{self.addr[name]}/24", "dev", host_end)
            _ip("-n", ns, "link", "set", host_end, "up")

    def ns(self, name: str) -> str:
        return f"{self.tag}-{name}"

    def close(self) -> None:
        for name in self.names:
            subprocess.run(["ip", "netns", "del", self.ns(name)], capture_output=True, timeout=20)
        subprocess.run(["ip", "netns", "del", self.switch], capture_output=True, timeout=20)


def _in(hosts: Hosts, name: str, args: list[str], log: Path) -> Process:
    """``python args`` on host ``name`` (``ip netns exec`` execs it: the PID is python's)."""
    return Process(["-c", _EXEC, hosts.ns(name), *args], log)


# Process runs sys.executable; this re-executes the same interpreter inside the namespace
_EXEC = "import os, sys; os.execvp('ip', ['ip', 'netns', 'exec', sys.argv[1], sys.executable, *sys.argv[2:]])"


@pytest.fixture
def fleet_across_hosts(tmp_path: Path) -> Iterator[tuple[Hosts, Path, list[Process]]]:
    hosts = Hosts(["ground", "sim", "hosta", "hostb"])
    procs: list[Process] = []
    gcs: Process | None = None
    try:
        ground, sim = hosts.addr["ground"], hosts.addr["sim"]
        fleet_path = tmp_path / "fleet.toml"
        fleet_path.write_text(
            (REPO / "deploy" / "fleet.toml")
            .read_text()
            .replace('mavlink_host = "127.0.0.1"', f'mavlink_host = "{sim}"')
            .replace('router = "tcp/127.0.0.1:7447"', f'router = "tcp/{ground}:7447"')
        )
        fleet = load(fleet_path)
        assert fleet.network.n_agents == 57 and fleet.vehicle(1).host == sim
        f = ["--fleet", str(fleet_path)]
        deploy = REPO / "deploy"
        procs.append(
            _in(
                hosts,
                "ground",
                [
                    "-m",
                    "gcs",
                    "router",
                    *f,
                    "--config",
                    str(deploy / "zenoh-ground-router.json5"),
                    "--listen",
                    f"tcp/{ground}:7447",
                ],
                tmp_path / "ground-router.log",
            )
        )
        procs.append(_in(hosts, "sim", ["-m", "sitl.cli", *f], tmp_path / "sitl.log"))
        for host, groups in (("hosta", ("1-14", "15-28")), ("hostb", ("29-42", "43-57"))):
            procs.append(
                _in(
                    hosts,
                    host,
                    [
                        "-m",
                        "gcs",
                        "router",
                        *f,
                        "--config",
                        str(deploy / "zenoh-host-router.json5"),
                        "--connect",
                        f"tcp/{ground}:7447",
                    ],
                    tmp_path / f"{host}-router.log",
                )
            )
            for ids in groups:
                procs.append(
                    _in(
                        hosts,
                        host,
                        [
                            "-m",
                            "agent_bridge",
                            *f,
                            "--ids",
                            ids,
                            "--fleet-name",
                            fleet.name,
                            "--zenoh",
                            str(deploy / "zenoh-client.json5"),
                        ],
                        tmp_path / f"{host}-bridges-{ids}.log",
                    )
                )
        gcs = _in(hosts, "ground", ["-m", "gcs", "run", *f], tmp_path / "gcs.log")
        procs.append(gcs)
        yield hosts, fleet_path, procs
    finally:
        # the test is over: the gcs is not given the fleet's landing to wait for on SIGTERM
        # (test_live's test_sigterm_lands_the_fleet owns that), and then the rest stop
        if gcs is not None:
            gcs.kill()
        for p in reversed(procs):
            p.stop(timeout_s=60.0)
        hosts.close()


def _status(hosts: Hosts, fleet_path: Path) -> dict | None:
    out = subprocess.run(
        [
            "ip",
            "netns",
            "exec",
            hosts.ns("ground"),
            sys.executable,
            "-m",
            "gcs",
            "status",
            "--fleet",
            str(fleet_path),
            "--json",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return json.loads(out.stdout) if out.returncode == 0 and out.stdout.strip() else None


def test_the_default_mission_converges_across_four_hosts(fleet_across_hosts) -> None:
    hosts, fleet_path, procs = fleet_across_hosts
    fleet = load(fleet_path)
    m = fleet.mission
    desired = plan(
        fleet.network, fleet.targets(), m.centroid, m.regeneration_sigma_m, m.regeneration_resolution
    ).desired_positions
    end = time.monotonic() + 180.0
    status = None
    while time.monotonic() < end:
        for p in procs:
            assert p.alive(), p.log()[-3000:]
        status = _status(hosts, fleet_path)
        if status and status["converged_s"] is not None:
            break
        time.sleep(1.0)
    else:
        raise AssertionError(f"no convergence across hosts: {json.dumps(status)[-3000:]}")
    assert status["converged_s"] <= 15.0
    for row in status["agents"]:
        assert row["link"] == "ok" and row["armed"] and row["bridge"] == "active", row
        assert np.linalg.norm(np.subtract(row["pos"], desired[row["id"] - 1])) < 0.5, row
    # each host's bridges reached the others only through the routers: both host routers joined
    for host in ("hosta", "hostb"):
        log = next(p for p in procs if p.log_path.name == f"{host}-router.log").log()
        assert "joining tcp/" in log, log[-1000:]
