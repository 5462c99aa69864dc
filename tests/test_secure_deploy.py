"""A fleet on Zenoh with mutual TLS and the access-control list of ``gcs secure-configs``: the
certificates from deploy/tls/make-certs.sh, the router, the sitl, one bridge alone, two groups
of bridges and the gcs each with its own certificate, flying a 9-agent mission to its plan; a
bridge that forges another agent's state, a certificate the fleet does not know, and a process
without a certificate all get nothing through."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from support import LIVE_FLIGHT, REPO, Process, free_tcp_port, free_udp_base, write_fleet

from covernet.planning import plan
from fleet import keys
from fleet.codecs import AgentState
from fleet.fleetfile import load
from fleet.zsession import client_config
from gcs.secure import access_control, identities

FLEET = "secure"


def _session(config: Path) -> zenoh.Session:
    end = time.monotonic() + 20.0
    while True:
        try:
            return zenoh.open(client_config("unused", config))
        except zenoh.ZError:
            if time.monotonic() > end:
                raise
            time.sleep(0.3)


def test_the_acl_lets_a_bridge_publish_only_its_own_keys(tmp_path: Path) -> None:
    fleet = load(write_fleet(tmp_path / "f.toml", 20000, layers=1, name=FLEET))
    who = identities(fleet, {"rack": (7, 8, 9)})
    assert [i.name for i in who] == [
        "gcs",
        "sitl",
        "rack",
        "bridge-1",
        "bridge-2",
        "bridge-3",
        "bridge-4",
        "bridge-5",
        "bridge-6",
    ]
    acl = access_control(fleet, who)
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["own-rack"]["key_exprs"][:3] == [f"covernet/{FLEET}/agent/{a}/**" for a in (7, 8, 9)]
    assert rules["own-bridge-6"]["flows"] == ["ingress"]
    assert all("mission" not in k for k in rules["own-bridge-6"]["key_exprs"])


def test_a_bad_group_is_a_one_line_error(tmp_path: Path) -> None:
    fleet_path = write_fleet(tmp_path / "f.toml", 20000, layers=1, name=FLEET)
    certs = tmp_path / "certs"
    certs.mkdir()
    for group, expect in (("rack=7-12", "agent 10 is not in fleet"), ("rack", "expected NAME=IDS")):
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs",
                "secure-configs",
                "--fleet",
                str(fleet_path),
                "--certs",
                str(certs),
                "--out",
                str(tmp_path / "o"),
                "--group",
                group,
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
        assert expect in out.stderr or "no ca.pem" in out.stderr, out.stderr


@pytest.fixture
def secure_fleet(tmp_path: Path):
    port = free_tcp_port()
    fleet_path = write_fleet(
        tmp_path / "fleet.toml", free_udp_base(9), layers=1, name=FLEET, router_port=port
    )
    fleet = load(fleet_path)
    certs, conf = tmp_path / "certs", tmp_path / "conf"
    names = ["gcs", "sitl", "leaders", "rack", "bridge-6", "stranger"]
    subprocess.run(
        ["bash", str(REPO / "deploy" / "tls" / "make-certs.sh"), str(certs), "IP:127.0.0.1", *names],
        check=True,
        capture_output=True,
        timeout=120,
    )
    endpoint = f"tls/127.0.0.1:{port}"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "secure-configs",
            "--fleet",
            str(fleet_path),
            "--certs",
            str(certs),
            "--out",
            str(conf),
            "--listen",
            endpoint,
            "--connect",
            endpoint,
            "--group",
            "leaders=1-5",
            "--group",
            "rack=7-9",
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
        timeout=60,
    )
    # a certificate the CA signed but the fleet's ACL does not name
    (conf / "client-stranger.json5").write_text(
        (conf / "client-bridge-6.json5").read_text().replace("bridge-6.", "stranger.")
    )
    fleet_arg = ["--fleet", str(fleet_path)]
    v6 = fleet.vehicle(6)
    procs: list[Process] = []
    gcs: Process | None = None
    try:
        procs.append(
            Process(
                ["-m", "gcs", "router", *fleet_arg, "--config", str(conf / "router.json5")],
                tmp_path / "router.log",
            )
        )
        procs.append(
            Process(
                ["-m", "sitl.cli", *fleet_arg, "--zenoh", str(conf / "client-sitl.json5")],
                tmp_path / "sitl.log",
            )
        )
        for group, ids in (("leaders", "1-5"), ("rack", "7-9")):
            procs.append(
                Process(
                    [
                        "-m",
                        "agent_bridge",
                        *fleet_arg,
                        "--ids",
                        ids,
                        "--zenoh",
                        str(conf / f"client-{group}.json5"),
                    ],
                    tmp_path / f"bridges-{group}.log",
                )
            )
        procs.append(
            Process(
                [
                    "-m",
                    "agent_bridge",
                    "--id",
                    "6",
                    "--mavlink",
                    f"udpout:{v6.host}:{v6.port}",
                    "--zenoh",
                    str(conf / "client-bridge-6.json5"),
                    "--fleet-name",
                    FLEET,
                ],
                tmp_path / "bridge-6.log",
            )
        )
        gcs = Process(
            ["-m", "gcs", "run", *fleet_arg, "--zenoh", str(conf / "client-gcs.json5")],
            tmp_path / "gcs.log",
        )
        procs.append(gcs)
        yield fleet, conf, procs
    finally:
        # the test is over: the gcs is not given the fleet's landing to wait for on SIGTERM
        # (test_live's test_sigterm_lands_the_fleet owns that), and then the rest stop
        if gcs is not None:
            gcs.kill()
        for p in reversed(procs):
            p.stop(timeout_s=60.0)


def _status(session: zenoh.Session) -> dict | None:
    replies = [r for r in session.get(keys.gcs_status(FLEET), timeout=3.0) if r.ok is not None]
    return json.loads(replies[0].ok.payload.to_bytes()) if replies else None


@LIVE_FLIGHT
def test_a_tls_fleet_with_access_control_flies_and_refuses_forgeries(secure_fleet) -> None:
    fleet, conf, procs = secure_fleet
    m = fleet.mission
    desired = plan(
        fleet.network, fleet.targets(), m.centroid, m.regeneration_sigma_m, m.regeneration_resolution
    ).desired_positions
    ground = _session(conf / "client-gcs.json5")
    try:
        end = time.monotonic() + 120.0
        status = None
        while time.monotonic() < end:
            for p in procs:
                assert p.alive(), p.log()[-2000:]
            status = _status(ground)
            if status and all(
                r["pos"] is not None and np.linalg.norm(np.subtract(r["pos"], desired[r["id"] - 1])) < 0.5
                for r in status["agents"]
            ):
                break
            time.sleep(0.5)
        else:
            raise AssertionError(f"no convergence over TLS: {json.dumps(status)[-2000:]}")

        heard: list[tuple[str, bytes]] = []
        sub = ground.declare_subscriber(
            f"covernet/{FLEET}/**", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes()))
        )
        forged = AgentState(6, 1, 0.0, time.time(), (999.0, 999.0, 10.0), (0.0, 0.0, 0.0), "active").encode()
        for name in ("rack", "stranger"):
            intruder = _session(conf / f"client-{name}.json5")
            for _ in range(10):
                intruder.put(keys.agent_state(FLEET, 6), forged)  # rack hosts 7-9, not 6
                intruder.put(keys.mission(FLEET), b'{"format":"covernet.mission/1"}')
                intruder.put(keys.command(FLEET, "land"), b"{}")
                time.sleep(0.05)
            intruder.close()
        time.sleep(1.0)
        sub.undeclare()
        assert heard, "the ground station hears the fleet"
        assert not [k for k, p in heard if p == forged or k.endswith(("/mission", "/cmd/land"))]
        assert any(k == keys.agent_state(FLEET, 6) for k, _ in heard)  # bridge 6's own states pass
        with pytest.raises(zenoh.ZError):  # no client certificate: the handshake fails
            plain = json.loads(
                "\n".join(
                    line
                    for line in (conf / "client-gcs.json5").read_text().splitlines()
                    if not line.startswith("//")
                )
            )
            tls = plain["transport"]["link"]["tls"]
            del tls["connect_private_key"], tls["connect_certificate"]
            plain["connect"]["timeout_ms"] = 3000
            zenoh.open(zenoh.Config.from_json5(json.dumps(plain)))
        status = _status(ground)
        assert status["phase"] == "coverage" and all(r["armed"] for r in status["agents"])
    finally:
        ground.close()
