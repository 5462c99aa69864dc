"""Who may speak on the fleet's router when ``gcs up`` runs it: Zenoh user/password
authentication and the fleet's access control, made per flight.

On the default single-host deployment (no ``[zenoh] config`` in the fleet file) any local
process could otherwise publish a mission or call ``cmd/land``. ``gcs up`` therefore makes, in
its own 0700 work folder, a 0600 dictionary of one random password per identity (``gcs``,
``sitl``, one per bridge process, ``operator``), a router config that requires them and allows
each identity only what its program does (:func:`gcs.secure.access_control`, the TLS
deployment's rules with usernames as subjects), and one 0600 client config per identity, which
it passes to its children with ``--zenoh``. A client without a password is refused at the
router; a bridge that publishes a mission or another agent's state is dropped there.

The operator's config is also written to :func:`operator_config_path` (``gcs status``,
``gcs cmd`` and ``gcs log`` find it there by the fleet's name) and removed when ``gcs up``
ends.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from fleet.fleetfile import Fleet
from gcs import secure

OPERATOR = "operator"


@dataclass(frozen=True)
class FleetCredentials:
    """The files one flight's router and clients use.

    Attributes:
        router_config: the router's JSON5 config (listener, authentication, access control).
        clients: identity name -> its client config (JSON5, 0600: it holds the password).
    """

    router_config: Path
    clients: dict[str, Path]


def _private(path: Path, text: str) -> Path:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def make(fleet: Fleet, bridge_groups: dict[str, tuple[int, ...]], folder: Path) -> FleetCredentials:
    """Write the credentials of one flight into ``folder`` (created 0700).

    Args:
        fleet: the fleet; its router endpoint is where the router listens.
        bridge_groups: bridge process name -> the agents it runs.
        folder: a folder of the user's own.
    """
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    who = [*secure.identities(fleet, bridge_groups), secure.Identity(OPERATOR)]
    passwords = {ident.name: secrets.token_hex(16) for ident in who}
    users = _private(folder / "zenoh-users.txt", "".join(f"{n}:{p}\n" for n, p in passwords.items()))
    router = {
        "mode": "router",
        "listen": {"endpoints": [fleet.zenoh.router]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(users)}}},
        "access_control": secure.access_control(fleet, who, subject="usernames"),
    }
    router_path = _private(folder / "zenoh-router.json5", json.dumps(router, indent=1))
    clients = {
        name: _private(
            folder / f"zenoh-{name}.json5", json.dumps(client_config(fleet.zenoh.router, name, pw))
        )
        for name, pw in passwords.items()
    }
    return FleetCredentials(router_path, clients)


def client_config(router: str, user: str, password: str) -> dict:
    """A client of ``router`` that logs in as ``user``."""
    return {
        "mode": "client",
        "connect": {"endpoints": [router]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
    }


def operator_config_path(fleet_name: str) -> Path:
    """Where ``gcs up`` leaves the operator's client config of a running fleet (per user)."""
    base = os.environ.get("XDG_RUNTIME_DIR") or str(Path.home() / ".cache")
    return Path(base) / "covernet" / f"{fleet_name}-operator.json5"


def publish_operator(creds: FleetCredentials, fleet_name: str) -> Path:
    """Copy the operator's config where the operator tools look (0700 folder, 0600 file)."""
    path = operator_config_path(fleet_name)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    return _private(path, f"// gcs up pid {os.getpid()}\n" + creds.clients[OPERATOR].read_text())


def withdraw_operator(fleet_name: str, published: Path | None) -> None:
    """Remove the operator's config that :func:`publish_operator` wrote (if still ours)."""
    if published is not None:
        published.unlink(missing_ok=True)


def operator_config(fleet: Fleet) -> Path | None:
    """The operator's client config of a running ``gcs up`` of this fleet, if there is one and
    the fleet file names no config of its own."""
    if fleet.zenoh.config is not None:
        return None
    path = operator_config_path(fleet.name)
    try:
        first = path.read_text().split("\n", 1)[0]
        pid = int(first.removeprefix("// gcs up pid "))
        os.kill(pid, 0)
    except (OSError, ValueError):
        return None  # none, or left by a gcs up that is gone (killed): the fleet is not its
    return path
