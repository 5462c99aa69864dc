"""A follower's use of its sensor's answers (agent_bridge/policy.py): what it decides on while
a new answer is on its way, and how many questions it keeps in flight."""

from __future__ import annotations

import numpy as np
import pytest
from support import REPO

from agent_bridge.policy import SENSOR_QUERY_TIMEOUT_S, BridgePolicy
from fleet.codecs import AgentState, ZoneQuery, ZoneTargets
from fleet.fleetfile import load
from gcs.mission import mission_for

WALL = 1000.0


@pytest.fixture
def follower():
    """A follower of the default mission whose three in-neighbours stand at a triangle."""
    mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 1, "coverage")
    agent_id = next(a for a, spec in mission.agents.items() if spec.role == "follower")
    bridge = BridgePolicy(agent_id)
    bridge.set_mission(mission)
    bridge.pos_m, bridge.position_wall, bridge.sim_time_s = np.array([1.0, 1.0, 10.0]), WALL, 50.0
    return bridge


def _neighbours_at(bridge: BridgePolicy, corners: np.ndarray, wall: float) -> None:
    """The in-neighbours' states at ``corners`` ``(3, 2)``, and the vehicle's own position,
    all heard at ``wall``."""
    bridge.position_wall = wall
    for j, xy in zip(bridge.in_neighbours, corners, strict=True):
        state = AgentState(j, 1, 50.0, wall, (float(xy[0]), float(xy[1]), 10.0), (0.0, 0.0, 0.0), "active", 0)
        bridge.on_neighbour(state, wall)


TRIANGLE = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])


def test_a_regenerated_answer_is_carried_onto_a_zone_that_moved(follower: BridgePolicy) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    _, query = follower.decide(WALL)
    assert query is not None and query.margin_m > 0  # no answer yet: it asks, widened
    stand_ins = np.array([[2.0, 2.0, 0.0], [3.0, 1.0, 0.0], [1.0, 3.0, 0.0]])
    follower.on_sensor(query, ZoneTargets(stand_ins, np.ones(3), regenerated=True))
    # the zone moves by 0.3 m: the stand-ins move with it (same barycentric coordinates), and
    # the widened zone is known to hold no target, so it does not ask again
    _neighbours_at(follower, TRIANGLE + 0.3, WALL + 0.05)
    setpoint, query = follower.decide(WALL + 0.05)
    assert query is None
    assert follower.zone_state == "regenerated" and follower.zone_count == 0  # no real target
    assert np.allclose(setpoint[:2], [2.3, 2.3], atol=1e-6)  # the carried stand-ins' centroid
    # a vertex moves farther than the sensor margin: it asks for this zone exactly, and decides
    # on the carried stand-ins meanwhile
    moved = TRIANGLE + np.array([[0.0, 0.0], [follower.mission.sensor_margin_m + 0.5, 0.0], [0.0, 0.0]])
    _neighbours_at(follower, moved, WALL + 0.1)
    setpoint, query = follower.decide(WALL + 0.1)
    assert query is not None and query.regenerate and np.allclose(query.zone, moved)
    assert follower.zone_state == "regenerated"


def test_a_zone_short_of_one_target_blends_in_its_regeneration(follower: BridgePolicy) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    _, query = follower.decide(WALL)
    # one target 0.051 (barycentric) inside a face: it counts for half its mass
    lone = np.array([[5.0, 0.51, 0.0]])
    follower.on_sensor(query, ZoneTargets(lone, np.ones(1)))
    setpoint, query = follower.decide(WALL + 0.01)
    assert follower.zone_state == "ok" and follower.zone_count == 1
    # until the regeneration comes it flies to what it counts, and asks for this zone's
    assert np.allclose(setpoint[:2], lone[0, :2], atol=1e-6)
    assert query is not None and query.regenerate and np.allclose(query.zone, TRIANGLE)
    assert ZoneQuery.decode(query.encode()).regenerate  # on the wire too
    stand_in = np.array([[2.0, 2.0, 0.0]])
    follower.on_sensor(query, ZoneTargets(stand_in, np.ones(1), regenerated=True))
    _neighbours_at(follower, TRIANGLE, WALL + 0.02)
    setpoint, query = follower.decide(WALL + 0.02)
    expect = 0.5 * lone[0, :2] + 0.5 * stand_in[0, :2]
    assert query is None and follower.zone_state == "ok"
    assert np.allclose(setpoint[:2], expect, atol=1e-6)
    # the zone moves past the tolerance: the regeneration serves while young, then it asks again
    _neighbours_at(follower, TRIANGLE + 0.1, WALL + 0.03)
    assert follower.decide(WALL + 0.03)[1] is None
    follower.sim_time_s += 0.6
    _neighbours_at(follower, TRIANGLE + 0.2, WALL + 0.04)
    query = follower.decide(WALL + 0.04)[1]
    assert query is not None and query.regenerate


def test_a_zone_with_targets_only_in_the_margin_asks_for_its_regeneration(follower: BridgePolicy) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    _, query = follower.decide(WALL)
    outside = np.array([[11.0, 11.0, 0.0], [-1.0, 4.0, 0.0]])  # in the widened zone, not the zone
    follower.on_sensor(query, ZoneTargets(outside, np.ones(2)))
    _neighbours_at(follower, TRIANGLE + 0.1, WALL + 0.05)
    _, query = follower.decide(WALL + 0.05)
    assert follower.zone_state == "empty"  # nothing inside yet: it keeps its weights
    assert query is not None and query.regenerate
    follower.on_sensor(query, ZoneTargets(np.array([[3.0, 3.0, 0.0]]), np.ones(1), regenerated=True))
    _neighbours_at(follower, TRIANGLE + 0.2, WALL + 0.1)
    setpoint, query = follower.decide(WALL + 0.1)
    # the widened answer still covers the zone and the regenerated one serves it: no query
    assert query is None and follower.zone_state == "regenerated"
    assert np.allclose(setpoint[:2], [3.1, 3.1], atol=1e-6)


def test_the_query_timeout_is_simulated_time(follower: BridgePolicy) -> None:
    assert follower.query_timeout_wall_s() == pytest.approx(SENSOR_QUERY_TIMEOUT_S)
    follower.pace.asked = 0.05  # a fleet asked to run at 1/20 real time waits 20 times longer
    assert follower.query_timeout_wall_s() == pytest.approx(SENSOR_QUERY_TIMEOUT_S / 0.05)


def test_one_zone_query_in_flight_until_answered_or_timed_out(follower: BridgePolicy) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    assert follower.decide(WALL)[1] is not None
    # the zone keeps moving, the answer is late (a slow fleet's sitl): no second question
    for k in range(1, 10):
        wall = WALL + k * 0.05
        _neighbours_at(follower, TRIANGLE + 0.5 * k, wall)
        assert follower.decide(wall)[1] is None
    # past the query's own timeout it asks again
    wall = WALL + follower.query_timeout_wall_s() + 0.01
    _neighbours_at(follower, TRIANGLE + 6.0, wall)
    query = follower.decide(wall)[1]
    assert isinstance(query, ZoneQuery)
    assert follower.stats.queries == 2
