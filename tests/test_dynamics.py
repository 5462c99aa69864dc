"""Vehicle dynamics: the 14-state quadcopter under exact feedback linearization, its 4th-order
stand-in, their limits and ground contact, and the battery."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet.errors import GainError
from covernet.gains import discretize, gains_from_poles
from fleet.frames import rotation_map
from sitl.airframe import GRAVITY_M_S2, Airframe
from sitl.battery import Battery
from sitl.linear import LinearFleet4
from sitl.quadrotor import QuadrotorFleet14

AIRFRAME = Airframe()
GAINS = gains_from_poles([-2.0] * 4)
DT_S = 0.01
MODELS = [QuadrotorFleet14, LinearFleet4]


def make_fleet(model, start_m: np.ndarray, yaw_rad=0.0, gains_k=None):
    """A fleet of ``len(start_m)`` vehicles placed at rest at ``start_m`` ``(N, 3)``."""
    start_m = np.atleast_2d(np.asarray(start_m, dtype=float))
    fleet = model(len(start_m), AIRFRAME, GAINS.as_array() if gains_k is None else gains_k)
    fleet.reset(slice(None), start_m, yaw_rad)
    return fleet


def fly(fleet, setpoint_m, duration_s: float, yaw_rad=0.0, active=True, setpoint_vel_m_s=0.0, record=None):
    """Step ``fleet`` for ``duration_s``; ``record(fleet)`` after every step, results returned."""
    samples = []
    for _ in range(round(duration_s / DT_S)):
        fleet.step(DT_S, setpoint_m, setpoint_vel_m_s, yaw_rad, active)
        if record is not None:
            samples.append(record(fleet))
    return samples


def tilt_rad(fleet) -> np.ndarray:
    roll, pitch, _ = fleet.attitude()
    return np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0))


# ---------------------------------------------------------------------------------------------
# hover and the exact linearization


@pytest.mark.parametrize("model", MODELS)
def test_hover_holds_position(model) -> None:
    start = np.array([[3.0, -4.0, 10.0], [-20.0, 7.0, 35.0]])
    fleet = make_fleet(model, start, yaw_rad=0.5)
    fly(fleet, start, 5.0, yaw_rad=0.5)
    np.testing.assert_allclose(fleet.pos_m, start, atol=1e-9)
    np.testing.assert_allclose(fleet.vel_m_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(fleet.thrust_n, AIRFRAME.weight_n, rtol=1e-9)
    roll, pitch, yaw = fleet.attitude()
    np.testing.assert_allclose([roll, pitch], 0.0, atol=1e-9)
    np.testing.assert_allclose(yaw, 0.5, atol=1e-9)
    assert not fleet.on_ground().any()


@pytest.mark.parametrize("model", MODELS)
def test_state_attributes_are_live_views(model) -> None:
    fleet = make_fleet(model, [[0.0, 0.0, 10.0]])
    pos = fleet.pos_m
    fly(fleet, [[1.0, 0.0, 10.0]], 0.5)
    assert pos[0, 0] > 0.01  # the array read before the steps moved with the vehicle
    np.testing.assert_array_equal(pos, fleet.pos_m)
    fleet.pos_m = [[5.0, 6.0, 7.0]]
    np.testing.assert_array_equal(pos, [[5.0, 6.0, 7.0]])


def test_linearization_is_exact() -> None:
    """From a general state (tilted, turning, thrust changing), the 14-state vehicle's
    ``r''''`` is the law's ``v``, and its reported derivatives are each other's."""
    rng = np.random.default_rng(3)
    n = 8
    fleet = make_fleet(QuadrotorFleet14, np.column_stack([rng.uniform(-5, 5, (n, 2)), np.full(n, 10.0)]))
    fleet.euler_rad = np.column_stack([rng.uniform(-0.4, 0.4, (n, 2)), rng.uniform(-3, 3, n)])
    fleet.euler_rate_rad_s = rng.uniform(-1.0, 1.0, (n, 3))
    fleet.thrust_n[:] = AIRFRAME.weight_n * rng.uniform(0.8, 1.5, n)
    fleet.thrust_rate_n_s[:] = rng.uniform(-5.0, 5.0, n)
    fleet.vel_m_s = rng.uniform(-2.0, 2.0, (n, 3))
    sp_pos = fleet.pos_m + rng.uniform(-2.0, 2.0, (n, 3))
    sp_vel = rng.uniform(-1.0, 1.0, (n, 3))
    yaw_sp = rng.uniform(-3.0, 3.0, n)
    k1, k2, k3, k4 = GAINS.as_array()
    accel, jerk = fleet.accel_m_s2(), fleet.jerk_m_s3()
    v = -k1 * jerk - k2 * accel - k3 * (fleet.vel_m_s - sp_vel) + k4 * (sp_pos - fleet.pos_m)

    h_s = 1e-6
    later = copy.deepcopy(fleet)
    later.step(h_s, sp_pos, sp_vel, yaw_sp, True)
    assert np.abs(v).max() > 10.0  # a demanding state, not a trivial one
    np.testing.assert_allclose((later.jerk_m_s3() - jerk) / h_s, v, atol=1e-2)
    np.testing.assert_allclose((later.accel_m_s2() - accel) / h_s, jerk, atol=1e-3)


def exact_reference(start_m: np.ndarray, setpoint_m: np.ndarray, steps: int) -> np.ndarray:
    """Positions ``(steps, N, 3)`` by covernet's exact discretization, from rest."""
    ad, bd = discretize(GAINS, DT_S)
    x = np.zeros((*start_m.shape, 4))
    x[..., 0] = start_m
    out = []
    for _ in range(steps):
        x = x @ ad.T + setpoint_m[..., None] * bd
        out.append(x[..., 0])
    return np.array(out)


def test_models_agree_without_binding_limits() -> None:
    """Achieved: the 14-state (RK4), LinearFleet4 and covernet's discretization agree to
    about 1e-8 m over 10 s at 100 Hz; asserted below 1e-6 m."""
    rng = np.random.default_rng(7)
    n = 6
    start = np.column_stack([rng.uniform(-30, 30, (n, 2)), np.full(n, 10.0)])
    setpoint = start + rng.uniform(-3.0, 3.0, (n, 3))
    yaw_sp = rng.uniform(-3.0, 3.0, n)  # turning while flying exercises the yaw coupling
    quad, linear = make_fleet(QuadrotorFleet14, start), make_fleet(LinearFleet4, start)

    def record(fleet):
        return (
            fleet.pos_m.copy(),
            tilt_rad(fleet),
            np.abs(fleet.euler_rate_rad_s).max(),
            fleet.thrust_n.copy(),
        )

    quad_run = fly(quad, setpoint, 10.0, yaw_rad=yaw_sp, record=record)
    linear_pos = np.array(fly(linear, setpoint, 10.0, yaw_rad=yaw_sp, record=lambda f: f.pos_m.copy()))
    quad_pos = np.array([r[0] for r in quad_run])
    reference = exact_reference(start, setpoint, len(quad_pos))

    # no limit bound on the way
    assert max(r[1].max() for r in quad_run) < 0.5 * AIRFRAME.max_tilt_rad
    assert max(r[2] for r in quad_run) < 0.5 * AIRFRAME.max_angular_rate_rad_s
    thrust = np.array([r[3] for r in quad_run])
    assert thrust.min() > AIRFRAME.min_thrust_n and thrust.max() < AIRFRAME.max_thrust_n

    assert np.abs(quad_pos - setpoint).max() > 2.0  # the flight went somewhere
    assert np.abs(quad_pos - reference).max() < 1e-6
    assert np.abs(linear_pos - reference).max() < 1e-6
    np.testing.assert_allclose(quad.attitude()[2], yaw_sp, atol=1e-4)


@pytest.mark.parametrize("model", MODELS)
def test_velocity_feed_forward_tracks_a_moving_setpoint(model) -> None:
    start = np.array([[0.0, 0.0, 10.0]])
    fleet = make_fleet(model, start)
    vel = np.array([[1.0, -0.5, 0.2]])
    for i in range(2000):
        t_s = i * DT_S
        fleet.step(DT_S, start + vel * t_s, vel, 0.0, True)
    # with v_d the law has no lag (without it: k3 |v| / k4 = 2.2 m), only the hold's half step
    np.testing.assert_allclose(fleet.pos_m, start + vel * (2000 - 0.5) * DT_S, atol=1e-4)
    np.testing.assert_allclose(fleet.vel_m_s, vel, atol=1e-3)


def test_mixed_gains_agree_per_vehicle() -> None:
    gains = [gains_from_poles([p] * 4).as_array() for p in (-2.0, -1.5, -2.0, -3.0)]
    start = np.array([[0.0, 0.0, 10.0]] * 4)
    setpoint = start + np.array([2.0, 1.0, -1.0])
    quad = make_fleet(QuadrotorFleet14, start, gains_k=np.array(gains))
    linear = make_fleet(LinearFleet4, start, gains_k=np.array(gains))
    quad_pos = np.array(fly(quad, setpoint, 3.0, record=lambda f: f.pos_m.copy()))
    linear_pos = np.array(fly(linear, setpoint, 3.0, record=lambda f: f.pos_m.copy()))
    assert np.abs(quad_pos - linear_pos).max() < 1e-6
    np.testing.assert_allclose(quad_pos[:, 0], quad_pos[:, 2], atol=1e-12)  # same gains, same path
    assert np.abs(quad_pos[:, 0] - quad_pos[:, 1]).max() > 0.1  # slower poles, another path


# ---------------------------------------------------------------------------------------------
# limits


@pytest.mark.slow
def test_large_step_binds_the_limits_and_still_arrives() -> None:
    start = np.array([[0.0, 0.0, 10.0]])
    setpoint = start + np.array([60.0, 0.0, 0.0])
    quad, linear = make_fleet(QuadrotorFleet14, start), make_fleet(LinearFleet4, start)

    def record(fleet):
        return (
            fleet.pos_m[0].copy(),
            tilt_rad(fleet)[0],
            fleet.thrust_n[0],
            np.abs(fleet.euler_rate_rad_s).max(),
        )

    run = fly(quad, setpoint, 30.0, record=record)
    pos = np.array([r[0] for r in run])
    tilt = np.array([r[1] for r in run])
    thrust = np.array([r[2] for r in run])
    rates = np.array([r[3] for r in run])

    assert tilt.max() <= AIRFRAME.max_tilt_rad + 1e-12
    assert tilt.max() > AIRFRAME.max_tilt_rad - 1e-6  # the limit did bind
    assert AIRFRAME.min_thrust_n <= thrust.min() and thrust.max() <= AIRFRAME.max_thrust_n
    assert rates.max() <= AIRFRAME.max_angular_rate_rad_s + 1e-12
    assert np.linalg.norm(quad.pos_m - setpoint) < 0.1
    # no longer the linear closed loop: far from what the unlimited law would do
    reference = exact_reference(start, setpoint, len(pos))[:, 0]
    assert np.abs(pos - reference).max() > 1.0

    linear_run = fly(linear, setpoint, 30.0, record=lambda f: (tilt_rad(f)[0], f.thrust_n[0]))
    linear_tilt, linear_thrust = np.array(linear_run).T
    assert linear_tilt.max() <= AIRFRAME.max_tilt_rad + 1e-9
    assert AIRFRAME.min_thrust_n - 1e-9 <= linear_thrust.min()
    assert linear_thrust.max() <= AIRFRAME.max_thrust_n + 1e-9
    assert np.linalg.norm(linear.pos_m - setpoint) < 0.1


@pytest.mark.parametrize("model", MODELS)
def test_thrust_limit_binds_on_a_fast_climb(model) -> None:
    start = np.array([[0.0, 0.0, 10.0]])
    fleet = make_fleet(model, start)
    thrust = np.array(fly(fleet, start + np.array([0.0, 0.0, 80.0]), 30.0, record=lambda f: f.thrust_n[0]))
    assert thrust.max() == pytest.approx(AIRFRAME.max_thrust_n, rel=1e-9)
    assert thrust.min() >= AIRFRAME.min_thrust_n - 1e-9
    np.testing.assert_allclose(fleet.pos_m, start + np.array([0.0, 0.0, 80.0]), atol=0.05)


# ---------------------------------------------------------------------------------------------
# ground


@pytest.mark.parametrize("model", MODELS)
def test_takeoff_from_the_ground(model) -> None:
    fleet = make_fleet(model, [[5.0, -3.0, 0.0]], yaw_rad=1.0)
    assert fleet.on_ground().all()
    assert fleet.thrust_n[0] == 0.0
    setpoint = np.array([[5.0, -3.0, 10.0]])
    heights = np.array(fly(fleet, setpoint, 20.0, yaw_rad=1.0, record=lambda f: f.pos_m[0, 2]))
    assert heights.min() >= 0.0
    assert heights[round(2.0 / DT_S)] > 1.0  # it left the ground
    assert not fleet.on_ground().any()
    np.testing.assert_allclose(fleet.pos_m, setpoint, atol=1e-3)
    np.testing.assert_allclose(fleet.vel_m_s, 0.0, atol=1e-3)
    assert fleet.thrust_n[0] == pytest.approx(AIRFRAME.weight_n, rel=1e-3)


@pytest.mark.parametrize("model", MODELS)
def test_disarmed_vehicle_falls_and_rests_on_the_ground(model) -> None:
    fleet = make_fleet(model, [[1.0, 2.0, 20.0], [0.0, 0.0, 10.0]])
    active = np.array([False, True])

    def record(f):
        return f.pos_m.copy(), f.thrust_n[0]

    run = fly(fleet, [[1.0, 2.0, 20.0], [0.0, 0.0, 10.0]], 5.0, active=active, record=record)
    heights = np.array([r[0][0, 2] for r in run])
    assert heights.min() >= 0.0
    assert all(r[1] == 0.0 for r in run)  # no thrust while disarmed
    landed = int(np.argmax(heights <= 0.0))
    assert heights[landed] == 0.0
    # drag only slows the fall: not before the vacuum free-fall time
    assert landed * DT_S >= math.sqrt(2 * 20.0 / GRAVITY_M_S2) - DT_S
    assert fleet.on_ground()[0] and not fleet.on_ground()[1]
    np.testing.assert_allclose(fleet.pos_m[0], [1.0, 2.0, 0.0], atol=1e-12)  # fell straight down
    np.testing.assert_allclose(fleet.vel_m_s[0], 0.0, atol=0.0)
    np.testing.assert_allclose(fleet.accel_m_s2()[0], 0.0, atol=0.0)
    np.testing.assert_allclose(fleet.pos_m[1], [0.0, 0.0, 10.0], atol=1e-9)  # the other hovers on


@pytest.mark.parametrize("model", MODELS)
def test_ground_holds_a_vehicle_commanded_below_it(model) -> None:
    fleet = make_fleet(model, [[0.0, 0.0, 0.0]])
    heights = fly(fleet, [[3.0, 0.0, -5.0]], 5.0, record=lambda f: f.pos_m[0, 2])
    assert max(heights) == 0.0
    assert fleet.on_ground()[0]
    np.testing.assert_allclose(fleet.pos_m[0], 0.0, atol=0.0)  # friction: no sliding
    roll, pitch, _ = fleet.attitude()
    assert roll[0] == 0.0 and pitch[0] == 0.0
    # the law, blind to the ground, settles where -k2 r'' = k4 (z_d - z), less than the weight
    # (to within the contact's step: the ground stops the sinking only at the end of each step)
    expected_n = AIRFRAME.mass_kg * (GRAVITY_M_S2 - 5.0 * GAINS.k4 / GAINS.k2)
    assert fleet.thrust_n[0] == pytest.approx(expected_n, rel=1e-2)


# ---------------------------------------------------------------------------------------------
# attitude


@pytest.mark.parametrize("model", MODELS)
def test_yaw_follows_its_setpoint_the_short_way(model) -> None:
    fleet = make_fleet(model, [[0.0, 0.0, 10.0], [0.0, 0.0, 10.0]], yaw_rad=np.array([0.0, 3.0]))
    targets = np.array([1.0, -3.0])  # the second is 0.28 rad away across +-pi
    yaws = np.array(
        fly(fleet, [[0.0, 0.0, 10.0]] * 2, 5.0, yaw_rad=targets, record=lambda f: f.attitude()[2])
    )
    np.testing.assert_allclose(yaws[-1], targets, atol=1e-3)
    assert np.abs(yaws[:, 1]).min() > 2.8  # it never swung round through 0
    np.testing.assert_allclose(fleet.pos_m, [[0.0, 0.0, 10.0]] * 2, atol=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_accelerating_east_pitches_the_thrust_axis_east(model) -> None:
    fleet = make_fleet(model, [[0.0, 0.0, 10.0]])
    fly(fleet, [[5.0, 0.0, 10.0]], 0.3)
    roll, pitch, _ = fleet.attitude()
    assert pitch[0] > math.radians(2.0)
    assert abs(roll[0]) < 1e-9
    assert fleet.accel_m_s2()[0, 0] > 0.5


@pytest.mark.parametrize("model", MODELS)
def test_attitude_points_the_thrust_axis_along_the_specific_force(model) -> None:
    """``attitude()`` through fleet.frames.rotation_map gives b = (r'' + g e3) / |r'' + g e3|."""
    rng = np.random.default_rng(11)
    n = 5
    start = np.column_stack([rng.uniform(-10, 10, (n, 2)), np.full(n, 20.0)])
    fleet = make_fleet(model, start, yaw_rad=rng.uniform(-3, 3, n))
    fly(fleet, start + rng.uniform(-4, 4, (n, 3)), 0.8, yaw_rad=rng.uniform(-3, 3, n))
    b = rotation_map(*fleet.attitude())[..., :, 2]
    force = fleet.accel_m_s2() + np.array([0.0, 0.0, GRAVITY_M_S2])
    np.testing.assert_allclose(b, force / np.linalg.norm(force, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(fleet.thrust_n, AIRFRAME.mass_kg * np.linalg.norm(force, axis=1), rtol=1e-9)
    assert tilt_rad(fleet).max() > math.radians(3.0)


# ---------------------------------------------------------------------------------------------
# robustness


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    spread_m=st.floats(1.0, 300.0),
    dt_s=st.sampled_from([0.005, 0.01, 0.02, 0.05]),
)
def test_no_nan_for_random_flights(seed: int, spread_m: float, dt_s: float) -> None:
    rng = np.random.default_rng(seed)
    n = 12
    start = np.column_stack([rng.uniform(-100, 100, (n, 2)), rng.uniform(0, 40, n) * (rng.random(n) < 0.7)])
    for model in MODELS:
        fleet = make_fleet(model, start, yaw_rad=rng.uniform(-4, 4, n))
        for i in range(150):
            if i % 50 == 0:
                setpoint = start + rng.uniform(-spread_m, spread_m, (n, 3))
                setpoint_vel = rng.uniform(-5, 5, (n, 3))
                yaw_sp = rng.uniform(-10, 10, n)
                active = rng.random(n) < 0.8
            fleet.step(dt_s, setpoint, setpoint_vel, yaw_sp, active)
            state = [fleet.pos_m, fleet.vel_m_s, fleet.accel_m_s2(), fleet.jerk_m_s3(), fleet.thrust_n]
            assert all(np.isfinite(a).all() for a in state)
            assert all(np.isfinite(a).all() for a in fleet.attitude())
            assert fleet.pos_m[:, 2].min() >= 0.0
            assert tilt_rad(fleet)[active].max(initial=0.0) <= AIRFRAME.max_tilt_rad + 1e-9
            assert fleet.thrust_n.max() <= AIRFRAME.max_thrust_n + 1e-9


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="max_tilt_rad"):
        Airframe(max_tilt_rad=math.radians(95))
    with pytest.raises(ValueError, match="max_thrust_to_weight"):
        Airframe(max_thrust_to_weight=0.9)
    with pytest.raises(GainError):
        QuadrotorFleet14(2, AIRFRAME, [1.0, 1.0, 5.0, 1.0])
    fleet = make_fleet(LinearFleet4, [[0.0, 0.0, 10.0]] * 3)
    with pytest.raises(ValueError, match="setpoint_pos_m"):
        fleet.step(DT_S, np.zeros((2, 3)), 0.0, 0.0, True)
    with pytest.raises(ValueError, match="dt_s"):
        fleet.step(0.0, np.zeros((3, 3)), 0.0, 0.0, True)


# ---------------------------------------------------------------------------------------------
# battery


def test_battery_drains_with_flight_time_and_thrust() -> None:
    battery = Battery(3, AIRFRAME)
    assert (battery.remaining_pct == 100.0).all()
    assert battery.voltage_v == pytest.approx(4 * 4.2)
    thrust = AIRFRAME.weight_n * np.array([1.0, 1.5, 1.0])
    armed = np.array([True, True, False])
    consumed, remaining = [], []
    for _ in range(60):
        battery.step(1.0, thrust, armed)
        consumed.append(battery.consumed_mah.copy())
        remaining.append(battery.remaining_pct.copy())
    consumed, remaining = np.array(consumed), np.array(remaining)
    assert (np.diff(consumed, axis=0) > 0).all()  # grows with flight time
    assert (np.diff(remaining, axis=0) < 0).all()  # and remaining falls from 100
    assert consumed[-1, 1] > consumed[-1, 0] > consumed[-1, 2]  # more at higher thrust; idle least
    hover_a = AIRFRAME.hover_current_a + AIRFRAME.idle_current_a
    assert battery.current_a[0] == pytest.approx(hover_a)
    assert consumed[-1, 0] == pytest.approx(hover_a * 60 / 3.6)
    assert remaining[-1, 0] == pytest.approx(100 * (1 - hover_a * 60 / 3.6 / AIRFRAME.battery_capacity_mah))
    assert battery.voltage_v[1] < battery.voltage_v[0] < battery.voltage_v[2] < 4 * 4.2  # sag and drain

    battery.reset(1)
    assert battery.remaining_pct[1] == 100.0 and battery.consumed_mah[1] == 0.0


def test_battery_empties_to_zero_percent() -> None:
    battery = Battery(1, AIRFRAME)
    for _ in range(40):
        battery.step(60.0, [AIRFRAME.weight_n * 1.2], [True])
    assert battery.remaining_pct[0] == 0.0
    assert battery.voltage_v[0] < 4 * 3.3


# ---------------------------------------------------------------------------------------------
# the sitl.dynamics facade


def test_dynamics_module_gathers_the_models() -> None:
    import sitl.dynamics

    moved = {
        "GRAVITY_M_S2": GRAVITY_M_S2,
        "Airframe": Airframe,
        "Battery": Battery,
        "LinearFleet4": LinearFleet4,
        "QuadrotorFleet14": QuadrotorFleet14,
    }
    assert sorted(sitl.dynamics.__all__) == sorted(moved)
    for name, obj in moved.items():
        assert getattr(sitl.dynamics, name) is obj
