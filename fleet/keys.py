"""Zenoh key expressions, in one place. Everything of a fleet lives under ``covernet/<fleet>/``.

mission                       the plan, published by the gcs and answered to late joiners
agent/<id>/state              an agent's position, velocity and time (its bridge)
agent/<id>/coverage           weights, zone target count, setpoint (its bridge)
world/targets                 the simulated sensor: a queryable answering a zone's targets
gcs/status                    the gcs's live fleet table (a queryable)
cmd/<verb>                    operator commands: start, hold, resume, land, rtl
alive/<kind>/<name>           liveliness tokens: gcs, sitl, bridge/<id>, recorder
"""

from __future__ import annotations

from fleet.ids import parse_agent_id

PREFIX = "covernet"

#: Operator commands the gcs and the bridges obey.
COMMANDS = ("start", "hold", "resume", "land", "rtl", "update")


def fleet_root(fleet: str) -> str:
    return f"{PREFIX}/{fleet}"


def mission(fleet: str) -> str:
    return f"{fleet_root(fleet)}/mission"


def agent_state(fleet: str, agent_id: int) -> str:
    return f"{fleet_root(fleet)}/agent/{int(agent_id)}/state"


def agent_coverage(fleet: str, agent_id: int) -> str:
    return f"{fleet_root(fleet)}/agent/{int(agent_id)}/coverage"


def all_agent_states(fleet: str) -> str:
    """Every agent's state: for the gcs and the recorder, never for a bridge."""
    return f"{fleet_root(fleet)}/agent/*/state"


def all_agent_coverage(fleet: str) -> str:
    return f"{fleet_root(fleet)}/agent/*/coverage"


def world_targets(fleet: str) -> str:
    return f"{fleet_root(fleet)}/world/targets"


def world_nearby(fleet: str, agent_id: int) -> str:
    """Agent ``agent_id``'s proximity sensor: the vehicles near it (the sitl publishes)."""
    return f"{fleet_root(fleet)}/world/nearby/{agent_id}"


def gcs_status(fleet: str) -> str:
    return f"{fleet_root(fleet)}/gcs/status"


def command(fleet: str, verb: str) -> str:
    if verb not in COMMANDS:
        raise ValueError(f"unknown command {verb!r} (one of {', '.join(COMMANDS)})")
    return f"{fleet_root(fleet)}/cmd/{verb}"


def all_commands(fleet: str) -> str:
    return f"{fleet_root(fleet)}/cmd/*"


def alive(fleet: str, kind: str, name: str = "") -> str:
    tail = f"/{name}" if name else ""
    return f"{fleet_root(fleet)}/alive/{kind}{tail}"


def all_alive(fleet: str) -> str:
    return f"{fleet_root(fleet)}/alive/**"


def agent_id_of(key: str) -> int | None:
    """The agent id in an ``.../agent/<id>/...`` key, or None if the key is not one."""
    parts = key.split("/")
    try:
        i = parts.index("agent")
        return parse_agent_id(parts[i + 1])
    except (ValueError, IndexError):
        return None
