"""The default deployment's logins (gcs/credentials.py), against a real ``gcs router`` on
loopback with the config ``gcs up`` makes: a process without a password is refused, a bridge
cannot publish a mission, a command or another agent's state, and the gcs and the operator
tools can do their work."""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

import pytest
import zenoh
from support import Process, free_tcp_port, free_udp_base, write_fleet

from fleet import keys
from fleet.fleetfile import load
from fleet.zsession import ZenohUnavailableError, open_client
from gcs import credentials


@pytest.fixture
def router(tmp_path: Path):
    fleet = load(
        write_fleet(tmp_path / "fleet.toml", free_udp_base(9), layers=1, router_port=free_tcp_port())
    )
    groups = {"bridges-1-5": (1, 2, 3, 4, 5), "bridges-6-9": (6, 7, 8, 9)}
    creds = credentials.make(fleet, groups, tmp_path / "zenoh")
    proc = Process(
        ["-m", "gcs", "router", "--fleet", str(fleet.path), "--config", str(creds.router_config)],
        tmp_path / "router.log",
    )
    sessions: list[zenoh.Session] = []

    def login(name: str | None) -> zenoh.Session:
        config = None if name is None else creds.clients[name]
        s = open_client(fleet.zenoh.router, config, 10.0 if name else 2.0)
        sessions.append(s)
        return s

    try:
        login("gcs")  # the router is up
        yield fleet, creds, login
    finally:
        for s in sessions:
            s.close()
        assert proc.stop() == 0, proc.log()


def test_the_credentials_are_the_user_s_alone(router) -> None:
    _, creds, _ = router
    folder = creds.router_config.parent
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for path in [creds.router_config, *creds.clients.values(), folder / "zenoh-users.txt"]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    assert set(creds.clients) == {"gcs", "sitl", "bridges-1-5", "bridges-6-9", "operator"}


def test_no_password_no_fleet_and_a_bridge_speaks_only_for_its_agents(router) -> None:
    fleet, _, login = router
    with pytest.raises(ZenohUnavailableError):
        login(None)  # what any local process would try on the default router
    gcs, bridge, other = login("gcs"), login("bridges-1-5"), login("bridges-6-9")
    got: list[tuple[str, bytes]] = []

    def take(sample: zenoh.Sample) -> None:
        got.append((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [other.declare_subscriber(keys.mission(fleet.name), take)]
    subs.append(other.declare_subscriber(keys.all_agent_states(fleet.name), take))
    commands: list[str] = []
    queryable = gcs.declare_queryable(
        keys.all_commands(fleet.name),
        lambda q: (commands.append(str(q.key_expr)), q.reply(q.key_expr, b"ok")),
    )
    time.sleep(1.0)
    bridge.put(keys.mission(fleet.name), b"forged mission")
    bridge.put(keys.agent_state(fleet.name, 7), b"forged state of agent 7")
    bridge.put(keys.agent_state(fleet.name, 3), b"own state")
    gcs.put(keys.mission(fleet.name), b"real mission")
    assert not [r for r in bridge.get(keys.command(fleet.name, "land"), timeout=2.0) if r.ok is not None]
    operator = login("operator")
    answers = [r for r in operator.get(keys.command(fleet.name, "hold"), timeout=5.0) if r.ok is not None]
    time.sleep(1.0)
    assert sorted(p for _, p in got) == [b"own state", b"real mission"]
    assert len(answers) == 1 and commands == [keys.command(fleet.name, "hold")]
    queryable.undeclare()
    for s in subs:
        s.undeclare()


def test_the_operator_tools_find_a_running_gcs_up_s_login(router, tmp_path: Path, monkeypatch) -> None:
    fleet, creds, _ = router
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "run"))
    assert credentials.operator_config(fleet) is None
    path = credentials.publish_operator(creds, fleet.name)
    assert credentials.operator_config(fleet) == path and stat.S_IMODE(path.stat().st_mode) == 0o600
    text = path.read_text()
    path.write_text(text.replace(f"pid {os.getpid()}", "pid 999999999"))  # a gcs up killed long ago
    assert credentials.operator_config(fleet) is None
    credentials.withdraw_operator(fleet.name, path)
    assert not path.exists()
