"""The sitl's autopilot rules in process, in simulated time: modes, arming, takeoff, guided
targets, failsafes, fence, RTL and landing. A point-mass vehicle that tracks the setpoint at a
bounded speed stands in for the dynamics, so every rule is tested without a socket."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.states import CopterMode
from sitl import autopilot as ap
from sitl import geofence
from sitl.answers import ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED
from sitl.params import ParamTable

DT_S = 0.01
SPEED_M_S = 8.0


class PointFleet:
    """N autopilots over point masses that move to their setpoint at up to ``SPEED_M_S``."""

    def __init__(self, n: int = 2) -> None:
        self.params = ParamTable(n, np.arange(1, n + 1))
        self.pilot = ap.Autopilot(n, self.params)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.t_s = 0.0

    def run(self, duration_s: float, heartbeat: bool = False) -> None:
        for _ in range(round(duration_s / DT_S)):
            self.t_s += DT_S
            if heartbeat:
                for v in range(self.pilot.n):
                    self.pilot.gcs_heartbeat(v)
            on_ground = self.pos[:, 2] <= ap.GROUND_M
            self.pilot.step(self.t_s, DT_S, self.pos, self.vel, on_ground)
            want = np.where(self.pilot.armed[:, None], self.pilot.setpoint, self.pos)
            step = want - self.pos
            dist = np.linalg.norm(step, axis=1, keepdims=True)
            limit = SPEED_M_S * DT_S
            step = np.where(dist > limit, step * limit / np.maximum(dist, 1e-12), step)
            self.vel = step / DT_S
            self.pos = self.pos + step
            self.pos[:, 2] = np.maximum(self.pos[:, 2], 0.0)

    def texts(self) -> list[str]:
        return [text for _, _, text in self.pilot.drain_events()]

    def airborne_in_guided(self, vehicle: int = 0, altitude_m: float = 10.0) -> None:
        assert self.pilot.set_mode(vehicle, CopterMode.GUIDED, self.pos[vehicle]).result == ACCEPTED
        assert self.pilot.arm(vehicle, self.pos[vehicle], 16.0).result == ACCEPTED
        assert self.pilot.takeoff(vehicle, altitude_m, self.pos[vehicle]).result == ACCEPTED
        self.run(altitude_m / 2.0 + 2.0, heartbeat=True)
        assert abs(self.pos[vehicle, 2] - altitude_m) < 0.1


@pytest.mark.parametrize("mode", sorted(ap.NO_ARM_MODES & ap.SUPPORTED_MODES))
def test_arming_is_refused_in_modes_arducopter_refuses(mode: int) -> None:
    f = PointFleet(1)
    f.pilot.set_mode(0, mode, f.pos[0])
    answer = f.pilot.arm(0, f.pos[0], 16.0)
    assert answer.result == FAILED and "Mode not armable" in answer.text
    assert not f.pilot.armed[0]


def test_unknown_mode_fails_and_keeps_the_mode() -> None:
    f = PointFleet(1)
    answer = f.pilot.set_mode(0, CopterMode.AUTO, f.pos[0])
    assert answer.result == FAILED and "not available" in answer.text
    assert f.pilot.mode[0] == CopterMode.STABILIZE


def test_prearm_checks_refuse_a_low_battery_unless_forced() -> None:
    f = PointFleet(1)
    f.pilot.set_mode(0, CopterMode.GUIDED, f.pos[0])
    low = f.pilot.arm(0, f.pos[0], 10.0)
    assert low.result == FAILED and low.text.startswith("PreArm: Battery")
    assert f.pilot.arm(0, f.pos[0], 10.0, force=True).result == ACCEPTED


def test_takeoff_needs_armed_guided_and_a_higher_altitude() -> None:
    f = PointFleet(1)
    assert f.pilot.takeoff(0, 10.0, f.pos[0]).result == TEMPORARILY_REJECTED  # not armed
    f.pilot.arm(0, f.pos[0], 16.0)
    assert f.pilot.takeoff(0, 10.0, f.pos[0]).text == "Takeoff: only in GUIDED"
    f.pilot.set_mode(0, CopterMode.GUIDED, f.pos[0])
    assert f.pilot.takeoff(0, 0.2, f.pos[0]).result == DENIED
    assert f.pilot.takeoff(0, 150.0, f.pos[0]).result == DENIED  # above the 100 m fence
    assert f.pilot.takeoff(0, float("nan"), f.pos[0]).result == DENIED
    assert f.pilot.takeoff(0, 10.0, f.pos[0]).result == ACCEPTED
    f.run(7.0)
    assert abs(f.pos[0, 2] - 10.0) < 0.1 and not f.pilot.taking_off[0]
    assert any(t.startswith("Takeoff complete") for t in f.texts())
    assert f.pilot.landed_state[0] == ap.IN_AIR


def test_guided_targets_are_refused_outside_guided_and_flown_inside() -> None:
    f = PointFleet(1)
    assert f.pilot.guided_target(0, np.array([5.0, 0, 10]), None, None, None) == "not in GUIDED"
    f.airborne_in_guided()
    bad = f.pilot.guided_target(0, np.array([np.nan, 0, 10]), None, None, None)
    assert bad == "target not finite or out of range"
    assert f.pilot.guided_target(0, np.array([20.0, -10.0, 12.0]), None, None, None) == ""
    for _ in range(100):  # 10 s of targets at 10 Hz
        f.pilot.guided_target(0, np.array([20.0, -10.0, 12.0]), None, None, None)
        f.run(0.1, heartbeat=True)
    assert np.allclose(f.pos[0], [20.0, -10.0, 12.0], atol=0.05)


def test_a_velocity_target_moves_the_vehicle_at_that_velocity() -> None:
    f = PointFleet(1)
    f.airborne_in_guided()
    start = f.pos[0].copy()
    for _ in range(20):
        f.pilot.guided_target(0, None, np.array([2.0, 0.0, 0.0]), None, None)
        f.run(0.1, heartbeat=True)
    assert f.pos[0, 0] - start[0] == pytest.approx(4.0, abs=0.3)


def test_stale_guided_targets_make_the_vehicle_hold_and_fresh_ones_resume() -> None:
    f = PointFleet(1)
    f.airborne_in_guided()
    f.pilot.guided_target(0, np.array([50.0, 0.0, 10.0]), None, None, None)
    f.run(f.params.value(0, "GUID_TIMEOUT") + 0.2, heartbeat=True)
    assert f.pilot.failsafe[0] & ap.FS_GUIDED_TIMEOUT
    assert "Guided setpoint timeout: holding position" in f.texts()
    held = f.pos[0].copy()
    f.run(1.0, heartbeat=True)
    assert np.allclose(f.pos[0], held, atol=0.05)
    f.pilot.guided_target(0, np.array([0.0, 0.0, 10.0]), None, None, None)
    assert not f.pilot.failsafe[0] & ap.FS_GUIDED_TIMEOUT
    assert "Guided setpoints resumed" in f.texts()


@pytest.mark.parametrize(("enable", "mode"), [(1, CopterMode.RTL), (5, CopterMode.LAND)])
def test_gcs_heartbeat_loss_triggers_the_configured_failsafe(enable: int, mode: int) -> None:
    f = PointFleet(1)
    f.params.set(0, "FS_GCS_ENABLE", enable)
    f.airborne_in_guided()
    f.run(f.params.value(0, "FS_GCS_TIMEOUT") - 1.0)
    assert f.pilot.mode[0] == CopterMode.GUIDED  # not yet
    f.run(1.5)
    assert f.pilot.mode[0] == mode and f.pilot.failsafe[0] & ap.FS_GCS
    f.pilot.gcs_heartbeat(0)
    assert not f.pilot.failsafe[0] & ap.FS_GCS and "GCS Failsafe Cleared" in f.texts()


def test_no_gcs_failsafe_before_a_gcs_is_heard() -> None:
    f = PointFleet(1)
    f.params.set(0, "FS_GCS_ENABLE", 1)
    f.pilot.set_mode(0, CopterMode.GUIDED, f.pos[0])
    f.pilot.arm(0, f.pos[0], 16.0)
    f.pilot.takeoff(0, 10.0, f.pos[0])
    f.run(20.0)  # never a heartbeat
    assert f.pilot.mode[0] == CopterMode.GUIDED and not f.pilot.failsafe[0] & ap.FS_GCS


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5000, 5000),
    y=st.floats(-5000, 5000),
    z=st.floats(0.0, 900.0),
)
def test_a_target_beyond_the_fence_is_pulled_inside_it(x: float, y: float, z: float) -> None:
    f = PointFleet(1)
    f.pilot.set_mode(0, CopterMode.GUIDED, f.pos[0])
    f.pilot.arm(0, f.pos[0], 16.0)
    assert f.pilot.guided_target(0, np.array([x, y, z]), None, None, None) == ""
    got = f.pilot.target_pos[0]
    margin = f.params.value(0, "FENCE_MARGIN")
    assert np.hypot(got[0], got[1]) <= f.params.value(0, "FENCE_RADIUS") - margin + 1e-9
    assert got[2] <= f.params.value(0, "FENCE_ALT_MAX") - margin + 1e-9
    if np.hypot(x, y) <= f.params.value(0, "FENCE_RADIUS") - margin:
        assert got[:2] == pytest.approx([x, y])


def test_disarm_in_flight_needs_the_force_code() -> None:
    f = PointFleet(1)
    f.airborne_in_guided()
    assert f.pilot.disarm(0, f.pos[0]).result == DENIED and f.pilot.armed[0]
    assert f.pilot.disarm(0, f.pos[0], force=True).result == ACCEPTED and not f.pilot.armed[0]


def test_rtl_climbs_returns_home_lands_and_disarms() -> None:
    f = PointFleet(1)
    f.airborne_in_guided(altitude_m=8.0)
    for _ in range(60):
        f.pilot.guided_target(0, np.array([40.0, 30.0, 8.0]), None, None, None)
        f.run(0.1, heartbeat=True)
    assert f.pilot.rtl(0, f.pos[0]).result == ACCEPTED
    top = 0.0
    for _ in range(600):
        f.run(0.1, heartbeat=True)
        top = max(top, f.pos[0, 2])
        if not f.pilot.armed[0]:
            break
    assert top >= f.params.value(0, "RTL_ALT") / 100.0 - 0.3  # climbed to RTL_ALT first
    assert not f.pilot.armed[0] and "Landed" in f.texts()
    assert np.hypot(*f.pos[0, :2]) < 0.6 and f.pos[0, 2] <= ap.GROUND_M
    assert f.pilot.landed_state[0] == ap.ON_GROUND


def test_land_descends_where_the_vehicle_is() -> None:
    f = PointFleet(2)
    f.airborne_in_guided(0)
    f.airborne_in_guided(1, altitude_m=12.0)
    where = f.pos[1, :2].copy()
    f.pilot.land(1, f.pos[1])
    f.run(0.5, heartbeat=True)
    assert f.pilot.landed_state[1] == ap.LANDING
    f.run(40.0, heartbeat=True)
    assert not f.pilot.armed[1] and np.allclose(f.pos[1, :2], where, atol=0.05)
    assert f.pilot.armed[0] and f.pos[0, 2] > 9.0  # the other vehicle is untouched


def test_a_fence_breach_in_flight_takes_the_fence_action() -> None:
    f = PointFleet(1)
    f.airborne_in_guided()
    f.params.set(0, "FENCE_ENABLE", 0)  # fly out past the circle with the fence off
    f.pos[0, :2] = f.pilot.setpoint[0, :2] = f.pilot.hold[0, :2] = (290.0, 0.0)
    for _ in range(40):
        f.pilot.guided_target(0, np.array([320.0, 0.0, 10.0]), None, None, None)
        f.run(0.1, heartbeat=True)
    assert np.hypot(*f.pos[0, :2]) > f.params.value(0, "FENCE_RADIUS")
    f.params.set(0, "FENCE_ENABLE", 1)
    f.run(0.1, heartbeat=True)
    assert f.pilot.failsafe[0] & ap.FS_FENCE and f.pilot.mode[0] == CopterMode.RTL
    assert "Fence breach (circle): RTL" in f.texts()


def test_fence_breaches_follow_the_fence_type_bits() -> None:
    params = ParamTable(3, np.arange(1, 4))
    pos = np.array([[0.0, 0.0, 150.0], [400.0, 0.0, 10.0], [0.0, 0.0, 10.0]])  # high, far, inside
    alt_out, circle_out = geofence.breaches(params, pos)
    assert alt_out.tolist() == [True, False, False] and circle_out.tolist() == [False, True, False]
    params.set(0, "FENCE_TYPE", 2)  # circle only
    params.set(1, "FENCE_ENABLE", 0)
    alt_out, circle_out = geofence.breaches(params, pos)
    assert not alt_out.any() and not circle_out.any()
    assert not geofence.fence_on(params, 0, 1) and geofence.fence_on(params, 0, 2)
    assert not geofence.fence_on(params, 1, 2) and geofence.fence_on(params, 2, 1)
