"""TLS and access control for a fleet spread over several hosts: the Zenoh router's config and
one client config per identity, derived from the fleet file.

Every process proves who it is with its own certificate (mutual TLS, the common name is the
identity: ``gcs``, ``sitl``, ``bridge-<id>``, or a group name for a host that runs several
bridges). The router denies by default and allows each identity only what its program does:

* everyone receives what it subscribed to or asked for under ``covernet/<fleet>/``;
* the ground station may do anything under its fleet's root;
* the sitl publishes the proximity readings and answers the world sensor;
* a bridge publishes only its own agents' ``agent/<id>/...`` keys and liveliness tokens, and
  subscribes to the mission, agents' states and proximity readings, and asks the world sensor.

A forged state (a bridge publishing another agent's key), a forged mission or command, and a
process without a certificate signed by the fleet's CA are all dropped at the router.
Certificates come from ``deploy/tls/make-certs.sh`` (openssl) or the operator's own PKI.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from fleet import keys
from fleet.errors import FleetError
from fleet.fleetfile import Fleet, load
from fleet.ids import parse_ids

#: Zenoh 1.x ACL message kinds.
ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


@dataclass(frozen=True)
class Identity:
    """A certificate's common name and the agents whose keys it may publish (bridges)."""

    name: str
    agents: tuple[int, ...] = ()


def identities(fleet: Fleet, groups: dict[str, tuple[int, ...]] | None = None) -> list[Identity]:
    """``gcs``, ``sitl``, every group of bridges, and ``bridge-<id>`` for every agent of no group.

    Args:
        groups: name -> agent ids, for hosts that run several bridges in one process.

    Raises:
        FleetError: a group names an agent the fleet does not have, or two groups share one.
    """
    groups = groups or {}
    n = fleet.network.n_agents
    owner: dict[int, str] = {}
    for name, ids in groups.items():
        for a in ids:
            if not 1 <= a <= n:
                raise FleetError(f"bridge group {name}: agent {a} is not in fleet {fleet.name} (1..{n})")
            if a in owner:
                raise FleetError(f"bridge group {name}: agent {a} is already in group {owner[a]}")
            owner[a] = name
    out = [Identity("gcs"), Identity("sitl")]
    out += [Identity(name, tuple(sorted(ids))) for name, ids in groups.items()]
    out += [Identity(f"bridge-{a}", (a,)) for a in range(1, n + 1) if a not in owner]
    return out


def access_control(fleet: Fleet, who: list[Identity], subject: str = "cert_common_names") -> dict:
    """The router's ``access_control`` table (Zenoh 1.x) for the fleet and its identities.

    Args:
        subject: how the router knows an identity: ``cert_common_names`` (mutual TLS) or
            ``usernames`` (user/password authentication, :mod:`gcs.credentials`). An identity
            named ``operator`` may ask the gcs for its status and send it commands.
    """
    name = fleet.name
    root = keys.fleet_root(name)
    rules = [
        _rule("deliver", ["egress"], ALL_MESSAGES, [f"{root}/**"]),
        _rule("ground-station", ["ingress"], ALL_MESSAGES, [f"{root}/**"]),
        _rule("sitl-publish", ["ingress"], ["put"], [keys.world_nearby(name, "*")]),
        _rule("sitl-answer", ["ingress"], ["declare_queryable", "reply"], [keys.world_targets(name)]),
        _rule("sitl-alive", ["ingress"], ["liveliness_token"], [keys.alive(name, "sitl")]),
        _rule(
            "bridge-listen",
            ["ingress"],
            ["declare_subscriber"],
            [keys.mission(name), keys.all_agent_states(name), keys.world_nearby(name, "*")],
        ),
        _rule("bridge-ask", ["ingress"], ["query"], [keys.mission(name), keys.world_targets(name)]),
        _rule(
            "bridge-watch",
            ["ingress"],
            ["declare_liveliness_subscriber", "liveliness_query"],
            [keys.alive(name, "gcs")],
        ),
        _rule("operator-ask", ["ingress"], ["query"], [keys.all_commands(name), keys.gcs_status(name)]),
    ]
    subjects = []
    policies = [
        {"rules": ["deliver", "ground-station"], "subjects": ["gcs"]},
        {"rules": ["deliver", "sitl-publish", "sitl-answer", "sitl-alive"], "subjects": ["sitl"]},
    ]
    for ident in who:
        subjects.append({"id": ident.name, subject: [ident.name]})
        if ident.name == "operator":
            policies.append({"rules": ["deliver", "operator-ask"], "subjects": [ident.name]})
        if not ident.agents:
            continue
        own = f"own-{ident.name}"
        rules.append(
            _rule(
                own,
                ["ingress"],
                ["put", "liveliness_token"],
                [f"{root}/agent/{a}/**" for a in ident.agents]
                + [keys.alive(name, "bridge", str(a)) for a in ident.agents],
            )
        )
        policies.append(
            {
                "rules": ["deliver", "bridge-listen", "bridge-ask", "bridge-watch", own],
                "subjects": [ident.name],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, flows: list[str], messages, key_exprs: list[str]) -> dict:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": key_exprs,
    }


def router_config(fleet: Fleet, who: list[Identity], listen: str, cert_dir: str) -> dict:
    """The router's whole config: TLS listener with client certificates required, and the ACL."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": f"{cert_dir}/ca.pem",
                    "listen_private_key": f"{cert_dir}/router.key",
                    "listen_certificate": f"{cert_dir}/router.pem",
                    "enable_mtls": True,
                }
            }
        },
        "access_control": access_control(fleet, who),
    }


def client_config(name: str, connect: str, cert_dir: str) -> dict:
    """One identity's client config: connect to the router over TLS with its certificate."""
    return {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": f"{cert_dir}/ca.pem",
                    "connect_private_key": f"{cert_dir}/{name}.key",
                    "connect_certificate": f"{cert_dir}/{name}.pem",
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                }
            }
        },
    }


def write_configs(
    fleet: Fleet,
    out_dir: Path,
    listen: str,
    connect: str,
    cert_dir: str,
    groups: dict[str, tuple[int, ...]] | None = None,
) -> list[Path]:
    """Write ``router.json5`` and ``client-<name>.json5`` for every identity; returns the paths."""
    who = identities(fleet, groups)
    out_dir.mkdir(parents=True, exist_ok=True)
    header = f"// generated by `gcs secure-configs` for fleet {fleet.name}; see deploy/README.md\n"
    written = []
    path = out_dir / "router.json5"
    path.write_text(header + json.dumps(router_config(fleet, who, listen, cert_dir), indent=2) + "\n")
    written.append(path)
    for ident in who:
        path = out_dir / f"client-{ident.name}.json5"
        path.write_text(header + json.dumps(client_config(ident.name, connect, cert_dir), indent=2) + "\n")
        written.append(path)
    return written


def _group(text: str) -> tuple[str, tuple[int, ...]]:
    name, sep, ids = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=IDS, e.g. rack-a=6-57")
    return name, tuple(parse_ids(ids))


def cmd_secure_configs(args: argparse.Namespace) -> int:
    fleet = load(args.fleet)
    cert_dir = args.cert_dir_on_hosts or str(args.certs.resolve())
    missing = [
        f"{n}.pem"
        for n in ["ca", "router", *(i.name for i in identities(fleet, dict(args.group or [])))]
        if args.cert_dir_on_hosts is None and not (args.certs / f"{n}.pem").is_file()
    ]
    if missing:
        print(
            f"gcs secure-configs: error: {args.certs}: no {', '.join(missing[:5])}"
            f"{' ...' if len(missing) > 5 else ''} (deploy/tls/make-certs.sh makes them)",
            file=sys.stderr,
        )
        return 2
    try:
        written = write_configs(fleet, args.out, args.listen, args.connect, cert_dir, dict(args.group or []))
    except FleetError as exc:
        print(f"gcs secure-configs: error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(written)} configs for fleet {fleet.name} -> {args.out}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "secure-configs",
        help="Zenoh TLS and access-control configs for a multi-host fleet",
        description=(
            "Write the router's config (TLS with client certificates, an access-control list under which a bridge "
            "may publish only its own agent/<id>/... keys) and one client config per identity (gcs, sitl, "
            "bridge-<id> or a named group of bridges)."
        ),
    )
    p.add_argument("--fleet", type=Path, default=None, help="fleet file (TOML); default deploy/fleet.toml")
    p.add_argument(
        "--certs", type=Path, required=True, help="directory of ca.pem, router.pem/.key and <name>.pem/.key"
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the configs")
    p.add_argument(
        "--listen", default="tls/127.0.0.1:7447", help="the router's endpoint (default tls/127.0.0.1:7447)"
    )
    p.add_argument(
        "--connect",
        default="tls/127.0.0.1:7447",
        help="the endpoint clients dial; its host must be in the router certificate (default tls/127.0.0.1:7447)",
    )
    p.add_argument(
        "--group",
        type=_group,
        action="append",
        metavar="NAME=IDS",
        help="a host running several bridges under one certificate, e.g. rack-a=6-57 (repeatable)",
    )
    p.add_argument(
        "--cert-dir-on-hosts",
        default=None,
        metavar="DIR",
        help="the certificates' directory as the hosts see it (e.g. /etc/covernet/tls); default: --certs",
    )
    p.set_defaults(func=cmd_secure_configs)
