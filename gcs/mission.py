"""The mission message the gcs publishes for a fleet file (``covernet/<fleet>/mission``)."""

from __future__ import annotations

from collections.abc import Callable

from covernet.network import ROLE_FOLLOWER
from covernet.planning import Plan, plan
from covernet.separation import clearance_of
from covernet.shaping import VEHICLE, ShapeLimits
from covernet.simulate import Flight, simulate
from covernet.targets import Targets
from fleet.codecs import AgentSpec, Mission
from fleet.fleetfile import Fleet

#: Zone queries widen the zone by this much, so a follower asks again only when it moves out.
SENSOR_MARGIN_M = 5.0
#: A neighbour state older than this (simulated seconds) is stale: the follower holds.
STALE_AFTER_S = 0.5


def mission_for(
    fleet: Fleet,
    version: int,
    phase: str,
    time_scale: float = 1.0,
    sensor_margin_m: float = SENSOR_MARGIN_M,
    stale_after_s: float = STALE_AFTER_S,
) -> Mission:
    """The fleet's mission: every agent's role, a follower's in-neighbours, a leader's fixed
    target (map frame), each vehicle's system id — never a follower's desired position.

    Args:
        fleet: the fleet file.
        version: the mission version (a new geometry gets a new one).
        phase: ``standby``, ``coverage``, ``hold``, ``land`` or ``rtl``.
        time_scale: simulated seconds per wall second (the sitl's speed factor).
        sensor_margin_m, stale_after_s: see the module constants.
    """
    net = fleet.network
    agents: dict[int, AgentSpec] = {}
    for agent in range(1, net.n_agents + 1):
        role = net.role(agent)
        sysid = fleet.vehicle(agent).system_id
        if role == ROLE_FOLLOWER:
            agents[agent] = AgentSpec(agent, role, net.neighbours_of(agent), None, sysid)
        else:
            x, y, z = (float(c) for c in net.leader_positions[agent - 1])
            agents[agent] = AgentSpec(agent, role, (), (x, y, z), sysid)
    m = fleet.mission
    return Mission(
        fleet=fleet.name,
        version=version,
        phase=phase,
        dim=m.dim,
        altitude_m=m.altitude_m,
        epsilon=m.epsilon,
        setpoint_rate_hz=m.setpoint_rate_hz,
        time_scale=time_scale,
        sensor_margin_m=sensor_margin_m,
        stale_after_s=stale_after_s,
        agents=agents,
        separation=m.separation,
        on_gcs_loss=m.on_gcs_loss,
        centroid=m.centroid,
    )


def plan_for(fleet: Fleet, targets: Targets, keep_clear: bool = True) -> Plan:
    """The mission's plan: Algorithm 1 with the fleet file's centroid form, weight bound and
    regeneration, each follower kept clear of the agents ranked before it by the distance the
    separation keeps at rest (none when the mission keeps no separation, or with
    ``keep_clear=False``: Algorithm 1's own plan). What ``gcs plan`` writes, ``gcs simulate``
    flies and ``gcs run`` judges."""
    m = fleet.mission
    return plan(
        fleet.network,
        targets,
        m.centroid,
        m.regeneration_sigma_m,
        m.regeneration_resolution,
        epsilon=m.epsilon,
        clearance=None if m.separation is None or not keep_clear else clearance_of(m.separation),
    )


def fly(
    fleet: Fleet,
    targets: Targets,
    duration_s: float,
    *,
    law_alone: bool = False,
    shaping: ShapeLimits | None = VEHICLE,
    progress: Callable[[float], None] | None = None,
    on_tick: Callable[..., None] | None = None,
) -> Flight:
    """The dry run of the fleet file's mission on ``targets`` (what ``gcs simulate`` flies):
    its gains, rate, weight bound, regeneration, centroid form and separation (none with
    ``law_alone``: the paper's law as written), from the fleet's spawn positions, ``duration_s``
    simulated seconds, on ArduCopter-shaped vehicles unless ``shaping`` says otherwise;
    ``on_tick`` as :func:`covernet.simulate.simulate`'s."""
    m = fleet.mission
    return simulate(
        fleet.network,
        targets,
        m.leader_gains,
        fleet.spawn_positions(),
        duration_s=duration_s,
        rate_hz=m.setpoint_rate_hz,
        epsilon=m.epsilon,
        sigma_m=m.regeneration_sigma_m,
        resolution=m.regeneration_resolution,
        progress=progress,
        follower_gains=m.follower_gains,
        separation=None if law_alone else m.separation,
        normalization=m.centroid,
        shaping=shaping,
        on_tick=on_tick,
    )
