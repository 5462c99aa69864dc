"""A follower's use of its sensor's answers (agent_bridge/bridge.py): what it decides on while
a new answer is on its way, and how many questions it keeps in flight."""

from __future__ import annotations

import numpy as np
import pytest
from support import REPO

from agent_bridge.bridge import SENSOR_QUERY_TIMEOUT_S, Bridge
from fleet.codecs import AgentState, ZoneQuery, ZoneTargets
from fleet.fleetfile import load
from gcs.mission import mission_for

WALL = 1000.0


@pytest.fixture
def follower():
    """A follower of the default mission whose three in-neighbours stand at a triangle."""
    mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 1, "coverage")
    agent_id = next(a for a, spec in mission.agents.items() if spec.role == "follower")
    bridge = Bridge(agent_id, "udpout:127.0.0.1:9")
    bridge.set_mission(mission)
    bridge.pos_m, bridge.position_wall, bridge.sim_time_s = np.array([1.0, 1.0, 10.0]), WALL, 50.0
    yield bridge
    bridge.close()


def _neighbours_at(bridge: Bridge, corners: np.ndarray, wall: float) -> None:
    """The in-neighbours' states at ``corners`` ``(3, 2)``, and the vehicle's own position,
    all heard at ``wall``."""
    bridge.position_wall = wall
    for j, xy in zip(bridge.in_neighbours, corners, strict=True):
        state = AgentState(j, 1, 50.0, wall, (float(xy[0]), float(xy[1]), 10.0), (0.0, 0.0, 0.0), "active", 0)
        bridge.on_neighbour(state, wall)


TRIANGLE = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])


def test_a_regenerated_answer_serves_a_zone_that_moved_until_the_next_answer(follower: Bridge) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    _, query = follower.decide(WALL)
    assert query is not None  # no answer yet: it asks
    stand_ins = np.array([[2.0, 2.0, 0.0], [3.0, 1.0, 0.0], [1.0, 3.0, 0.0]])
    follower.on_sensor(query, ZoneTargets(stand_ins, np.ones(3), regenerated=True))
    # the zone moves by 0.3 m: the regenerated answer no longer describes it exactly ...
    _neighbours_at(follower, TRIANGLE + 0.3, WALL + 0.05)
    setpoint, query = follower.decide(WALL + 0.05)
    assert query is not None and np.allclose(query.zone, TRIANGLE + 0.3)  # ... so it asks again,
    assert follower.zone_state == "ok" and follower.zone_count == 3  # and decides on it meanwhile
    # (before, it kept its last weights: a zone that moved every tick never matched again)
    assert np.allclose(setpoint[:2], [2.0, 2.0], atol=1e-6)  # the stand-ins' centroid


def test_one_zone_query_in_flight_until_answered_or_timed_out(follower: Bridge) -> None:
    _neighbours_at(follower, TRIANGLE, WALL)
    assert follower.decide(WALL)[1] is not None
    # the zone keeps moving, the answer is late (a slow fleet's sitl): no second question
    for k in range(1, 10):
        wall = WALL + k * 0.15
        _neighbours_at(follower, TRIANGLE + 0.5 * k, wall)
        assert follower.decide(wall)[1] is None
    # past the query's own timeout it asks again
    wall = WALL + SENSOR_QUERY_TIMEOUT_S + 0.01
    _neighbours_at(follower, TRIANGLE + 6.0, wall)
    query = follower.decide(wall)[1]
    assert isinstance(query, ZoneQuery)
    assert follower.stats.queries == 2
