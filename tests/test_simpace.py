"""The simulation's pace from a vehicle's clock, and the tick levels taken from it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support import REPO

from agent_bridge.policy import BridgePolicy
from covernet.separation import stop_room_m
from fleet.codecs import Nearby
from fleet.fleetfile import load
from fleet.simpace import (
    HEARTBEAT_MAX_WALL_S,
    LEVEL_RATIO,
    MAX_LEVEL,
    SimPace,
    heartbeat_period_wall_s,
    level_scale,
    pace_level,
)
from gcs.mission import mission_for
from sitl.server import CLIENT_EXPIRY_S


def feed(
    pace: SimPace, sim_per_wall: float, wall_s: float, start_wall: float = 0.0, start_sim: float = 0.0
) -> None:
    """Time stamps at 20 a simulated second of a clock that runs ``sim_per_wall`` (jittered
    arrival, as through a loaded machine)."""
    n = int(wall_s * 20)
    for k in range(n + 1):
        wall = start_wall + k * wall_s / n
        jitter = 0.01 * ((k * 7919) % 11 - 5) / 5
        pace.observe(start_sim + (wall - start_wall) * sim_per_wall, wall + jitter)


def test_the_asked_factor_until_a_pace_is_measured():
    pace = SimPace(0.1)
    assert pace.measured() is None
    assert pace.rate() == 0.1
    feed(pace, 0.05, 1.0)  # one wall second: too short a span to tell
    assert pace.measured() is None


def test_a_lagging_simulator_is_measured_and_its_pace_used():
    pace = SimPace(0.1)
    feed(pace, 0.04, 20.0)
    assert pace.measured() == pytest.approx(0.04, rel=0.02)
    assert pace.rate() == pytest.approx(0.04, rel=0.02)


def test_the_pace_used_never_exceeds_the_asked_factor():
    pace = SimPace(0.1)
    feed(pace, 0.12, 20.0)  # a simulator catching up in a burst
    assert pace.rate() == 0.1


def test_a_vehicle_reboot_starts_the_measurement_again():
    pace = SimPace(1.0)
    feed(pace, 1.0, 20.0, start_sim=500.0)
    feed(pace, 0.5, 1.0, start_wall=20.5)  # rebooted: its clock is back at 0
    assert pace.measured() is None
    feed(pace, 0.5, 5.0, start_wall=21.6, start_sim=0.6)
    assert pace.measured() == pytest.approx(0.5, rel=0.05)


def test_the_window_forgets_an_old_pace():
    pace = SimPace(1.0)
    feed(pace, 1.0, 30.0)
    feed(pace, 0.25, 30.0, start_wall=30.0, start_sim=30.0)
    assert pace.measured() == pytest.approx(0.25, rel=0.05)


def test_levels_step_down_from_the_asked_factor():
    assert level_scale(0.1, 0) == 0.1
    assert level_scale(0.1, 2) == pytest.approx(0.05)
    assert level_scale(0.1, 1) == pytest.approx(0.1 / LEVEL_RATIO)


def test_a_simulator_keeping_pace_keeps_the_asked_level():
    assert pace_level(1.0, 0.97, 0) == 0
    assert pace_level(1.0, None, 0) == 0
    assert pace_level(0.1, 0.078, 0) == 0  # the 489-agent flight: still faster than the next level


def test_a_lagging_simulator_moves_the_tick_down_but_never_below_its_pace():
    # the sitl at 0.0165 when asked for 0.03 (the 1,461-agent flight)
    level = pace_level(0.03, 0.0165, 0)
    assert level == 1
    assert 0.0165 < level_scale(0.03, level) < 0.0165 * LEVEL_RATIO
    for measured in np.geomspace(1e-4, 1.0, 200):
        scale = level_scale(1.0, pace_level(1.0, measured, 0))
        assert scale >= min(measured, 1.0) or pace_level(1.0, measured, 0) == MAX_LEVEL


def test_levels_hold_between_their_bounds_and_move_past_them():
    level = pace_level(1.0, 0.44, 0)
    assert level == 2  # 0.5: the slowest level still faster than 0.44 (with a 10 % margin)
    # a pace that moves a little either way keeps the level (no flapping between processes)
    for measured in (0.32, 0.4, 0.46, 0.47):
        assert pace_level(1.0, measured, level) == level
    assert pace_level(1.0, 0.31, level) == 3
    # the simulator nearly keeps up with the tick: back up
    assert pace_level(1.0, 0.48, level) == 1
    assert pace_level(1.0, 1.0, level) == 0


def test_the_slowest_level_is_a_floor():
    assert pace_level(1.0, 1e-6, 0) == MAX_LEVEL
    pace = SimPace(1.0)
    feed(pace, 0.0, 20.0)  # a frozen clock
    assert pace.rate() == level_scale(1.0, MAX_LEVEL)


def test_a_bridge_ages_its_proximity_reading_by_its_vehicles_clock():
    """The sitl runs at half the factor asked: a reading 8 wall seconds old is 0.4 simulated
    seconds old (usable; by the asked factor it would be 0.8 s, too old), and the vehicle it
    reports is carried 0.4 s along its velocity."""
    bridge = BridgePolicy(1)
    mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 1, "coverage", time_scale=0.1)
    bridge.set_mission(mission)
    for k in range(81):  # 20 wall seconds of a clock at 0.05x, up to wall 100 (sim 10)
        wall = 80.0 + 0.25 * k
        bridge.pace.observe(10.0 + (wall - 100.0) * 0.05, wall)
    bridge.pos_m, bridge.vel_m_s = np.array([0.0, 0.0, 10.0]), np.zeros(3)
    bridge.sim_time_s, bridge.position_wall = 10.0, 100.0
    # a vehicle 3 m east at sim 10.0, closing at 1 m/s
    bridge.on_nearby(Nearby(1, 10.0, np.array([[3.0, 0.0, 10.0]]), np.array([[-1.0, 0.0, 0.0]])), 100.0)
    sep = mission.separation
    out = bridge.separated(np.array([5.0, 0.0, 10.0]), 108.0)
    # it is at 2.6 m by now: this vehicle may take half the gap beyond the distance kept, less
    # half the other's stopping room
    assert out[0] == pytest.approx((2.6 - sep.rest_m) / 2 - stop_room_m(sep, 1.0) / 2, abs=1e-6)
    assert bridge.nearby_stale == 0
    # by the asked factor alone, the same reading is too old: the vehicle brakes where it is
    slow = BridgePolicy(1)
    slow.set_mission(replace(mission))
    slow.pos_m, slow.vel_m_s, slow.sim_time_s, slow.position_wall = bridge.pos_m, np.zeros(3), 10.0, 100.0
    slow.on_nearby(bridge.nearby, 100.0)
    assert np.array_equal(slow.separated(np.array([5.0, 0.0, 10.0]), 108.0), [0.0, 0.0, 10.0])
    assert slow.nearby_stale == 1


def test_heartbeats_go_once_a_simulated_second_within_the_sitls_client_expiry():
    assert heartbeat_period_wall_s(1.0) == 1.0
    assert heartbeat_period_wall_s(4.0) == 1.0  # faster than real time: still 1 Hz of wall time
    assert heartbeat_period_wall_s(0.25) == 4.0
    assert heartbeat_period_wall_s(0.01) == HEARTBEAT_MAX_WALL_S < CLIENT_EXPIRY_S
