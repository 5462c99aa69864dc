"""Vehicle dynamics of the simulated fleet: every vehicle in one fixed-step, vectorized stepper.

Two models of the same autopilot, with one public interface:

* :class:`QuadrotorFleet14` — the paper's 14-state quadcopter (appendix): position, velocity,
  Euler angles ``eta = [phi, theta, psi]`` and their rates, thrust ``p`` and its rate, with
  ``p'' = u1`` and ``eta'' = [u2, u3, u4]``. The autopilot is the paper's law on the exact
  input-state feedback linearization, so while no limit binds every axis is
  ``r'''' = v = -k1 r''' - k2 r'' - k3 (r' - v_d) + k4 (r_d - r)``. Integrated with RK4.
* :class:`LinearFleet4` — the cheaper stand-in: the 4th-order external dynamics per axis,
  stepped by the exact zero-order-hold discretization of :func:`covernet.gains.discretize`.

Both clamp the state to the airframe's limits after every step (thrust, tilt, their rates);
while a limit binds the vehicle follows the limited dynamics and is no longer linear. Both
have the same ground contact: ``z >= 0``; a vehicle pressed onto the ground stops sinking and,
unless pushed sideways harder than friction holds, stops sliding and sits level. A vehicle
that is not ``active`` (disarmed) has no thrust and falls with linear drag.

:class:`Battery` turns thrust into current, consumed charge, voltage and remaining percent.

Frame: the map frame, x east, y north, z up, metres, ``z = 0`` the ground at home; yaw is
measured from map east, counter-clockwise. The public arrays have one row per vehicle
(``(N, 3)``, ``(N,)``); inside, vectors are kept component-major, ``(3, N)``, so that every
component is one contiguous row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from covernet.gains import Gains, check_hurwitz, discretize

GRAVITY_M_S2 = 9.81
_E3 = np.array([[0.0], [0.0], [1.0]])  # (3, 1): broadcasts against (3, N)
_TWO_PI = 2.0 * math.pi
# Below these the input solve uses a floor instead of thrust and cos(roll)^2; they are reached
# only inside an RK4 stage of a vehicle whose state the limits clamp anyway (or a disarmed one).
_THRUST_FLOOR_FRACTION = 1e-3
_COS2_FLOOR = 1e-6
_TINY = 1e-12

# Rows of QuadrotorFleet14's packed (14, N) state.
_POS = slice(0, 3)
_VEL = slice(3, 6)
_EULER = slice(6, 9)
_EULER_RATE = slice(9, 12)
_ROLL, _PITCH, _YAW = 6, 7, 8
_ROLL_PITCH_RATE = slice(9, 11)
_THRUST = 12
_THRUST_RATE = 13
_STATE_ROWS = 14


@dataclass(frozen=True)
class Airframe:
    """Physical and autopilot constants shared by every vehicle of a fleet.

    Attributes:
        mass_kg: take-off mass.
        max_thrust_to_weight: full thrust over weight (> 1).
        min_thrust_fraction: idle thrust of an armed vehicle, as a fraction of its weight.
        max_tilt_rad: largest angle between the thrust axis and the vertical (< pi/2).
        max_thrust_rate_n_s: slew limit on the thrust rate ``p'``.
        max_angular_rate_rad_s: limit on each Euler angle rate.
        drag_per_s: linear drag on velocity while disarmed (under the law the linearization
            would cancel it, so it is not modelled then).
        ground_friction: largest ratio of horizontal to downward specific force the ground holds.
        k5, k6: yaw law ``psi'' = -k5 psi' - k6 (psi - psi_d)``, 1/s and 1/s^2.
        battery_capacity_mah, battery_cells: the pack.
        hover_current_a: pack current at hover thrust; it scales as ``(thrust/weight)^1.5``.
        idle_current_a: current drawn whether or not the motors run (avionics).
        battery_resistance_ohm: pack internal resistance, for the voltage sag.
    """

    mass_kg: float = 1.5
    max_thrust_to_weight: float = 2.5
    min_thrust_fraction: float = 0.1
    max_tilt_rad: float = math.radians(45.0)
    max_thrust_rate_n_s: float = 200.0
    max_angular_rate_rad_s: float = math.radians(360.0)
    drag_per_s: float = 0.1
    ground_friction: float = 0.5
    k5: float = 4.0
    k6: float = 4.0
    battery_capacity_mah: float = 5000.0
    battery_cells: int = 4
    hover_current_a: float = 15.0
    idle_current_a: float = 0.5
    battery_resistance_ohm: float = 0.02

    def __post_init__(self) -> None:
        checks = {
            "mass_kg must be > 0": self.mass_kg > 0,
            "max_thrust_to_weight must be > 1": self.max_thrust_to_weight > 1,
            "min_thrust_fraction must be in (0, 1)": 0 < self.min_thrust_fraction < 1,
            "max_tilt_rad must be in (0, pi/2)": 0 < self.max_tilt_rad < math.pi / 2,
            "max_thrust_rate_n_s must be > 0": self.max_thrust_rate_n_s > 0,
            "max_angular_rate_rad_s must be > 0": self.max_angular_rate_rad_s > 0,
            "drag_per_s must be >= 0": self.drag_per_s >= 0,
            "ground_friction must be >= 0": self.ground_friction >= 0,
            "k5 and k6 must be > 0": self.k5 > 0 and self.k6 > 0,
            "battery_capacity_mah must be > 0": self.battery_capacity_mah > 0,
            "battery_cells must be >= 1": self.battery_cells >= 1,
            "currents must be >= 0": self.hover_current_a >= 0 and self.idle_current_a >= 0,
            "battery_resistance_ohm must be >= 0": self.battery_resistance_ohm >= 0,
        }
        failed = [message for message, ok in checks.items() if not ok]
        if failed:
            raise ValueError(f"invalid airframe: {'; '.join(failed)}")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    @property
    def min_thrust_n(self) -> float:
        return self.min_thrust_fraction * self.weight_n

    @property
    def max_thrust_n(self) -> float:
        return self.max_thrust_to_weight * self.weight_n


# ---------------------------------------------------------------------------------------------
# shared pieces; vectors here are (3, N)


def _wrap_rad(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``."""
    return angle - _TWO_PI * np.floor((angle + math.pi) / _TWO_PI)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot product of two ``(3, N)`` arrays: ``(N,)``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(a, a))


def _rows(value, n: int, width: int | None, name: str) -> np.ndarray:
    """``value`` as a float array of shape ``(n, width)`` (or ``(n,)``), broadcasting allowed."""
    shape = (n,) if width is None else (n, width)
    try:
        return np.broadcast_to(np.asarray(value, dtype=float), shape)
    except ValueError:
        raise ValueError(f"{name} must broadcast to shape {shape}, got {np.shape(value)}") from None


def _gain_rows(gains_k, n: int) -> np.ndarray:
    """``(n, 4)`` Hurwitz-checked gain rows ``k1..k4``."""
    k = np.array(_rows(gains_k, n, 4, "gains_k"))
    for row in np.unique(k, axis=0):
        check_hurwitz(row)
    return k


def _indices(index, n: int) -> np.ndarray:
    """Vehicle index, index array, slice or ``(N,)`` bool mask as a 1-D index array."""
    return np.atleast_1d(np.arange(n)[index])


def _tracking_law(
    k: np.ndarray,
    pos_error_m: np.ndarray,
    vel_error_m_s: np.ndarray,
    accel_m_s2: np.ndarray,
    jerk_m_s3: np.ndarray,
) -> np.ndarray:
    """The paper's law with velocity feed-forward, ``v`` ``(3, N)`` in m/s^4, in the frame of
    its arguments (``(3, N)`` each; errors are setpoint minus state); ``k`` is ``(4, N)``."""
    return k[3] * pos_error_m - k[2] * vel_error_m_s - k[1] * accel_m_s2 - k[0] * jerk_m_s3


def _yaw_law(
    airframe: Airframe, yaw_rad: np.ndarray, yaw_rate_rad_s: np.ndarray, yaw_setpoint_rad: np.ndarray
) -> np.ndarray:
    """``psi''`` ``(N,)``, rad/s^2, taking the short way round to the setpoint."""
    return -airframe.k5 * yaw_rate_rad_s - airframe.k6 * _wrap_rad(yaw_rad - yaw_setpoint_rad)


def _rotate_yaw(vec: np.ndarray, cos_yaw: np.ndarray, sin_yaw: np.ndarray) -> np.ndarray:
    """``(3, N)`` vectors rotated about map z by the angles whose cosines and sines are given."""
    return np.array([cos_yaw * vec[0] - sin_yaw * vec[1], sin_yaw * vec[0] + cos_yaw * vec[1], vec[2]])


@dataclass(frozen=True)
class _HeadingAxis:
    """The thrust direction ``b = Rz(psi) c`` seen in the heading frame (the map frame turned by
    the yaw), where it is ``c(phi, theta) = [c(phi) s(theta), -s(phi), c(phi) c(theta)]``.

    All vectors ``(3, N)``, heading frame: ``d_roll``, ``d_pitch``, ``d_yaw`` are the partial
    derivatives of ``b``, ``rate`` is ``b'`` and ``curvature`` the part of ``b''`` quadratic in
    the Euler rates, so that ``b'' = d_roll phi'' + d_pitch theta'' + d_yaw psi'' + curvature``.
    """

    c: np.ndarray
    d_roll: np.ndarray
    d_pitch: np.ndarray
    d_yaw: np.ndarray
    rate: np.ndarray
    curvature: np.ndarray
    cos_roll: np.ndarray
    cos_yaw: np.ndarray
    sin_yaw: np.ndarray

    def to_map(self, vec: np.ndarray) -> np.ndarray:
        return _rotate_yaw(vec, self.cos_yaw, self.sin_yaw)

    def from_map(self, vec: np.ndarray) -> np.ndarray:
        return _rotate_yaw(vec, self.cos_yaw, -self.sin_yaw)


def _heading_axis(euler_rad: np.ndarray, euler_rate_rad_s: np.ndarray) -> _HeadingAxis:
    """The thrust axis and its derivatives for ``(3, N)`` Euler angles and rates.

    With ``Rz' = psi' Rz S`` (``S v = e3 x v``), ``Rz^T b' = c' + psi' S c`` and
    ``Rz^T b'' = c'' + psi'' S c + 2 psi' S c' + psi'^2 S S c``.
    """
    sf, cf = np.sin(euler_rad[0]), np.cos(euler_rad[0])
    st, ct = np.sin(euler_rad[1]), np.cos(euler_rad[1])
    wf, wt, wp = euler_rate_rad_s
    zero = np.zeros_like(sf)

    c = np.array([cf * st, -sf, cf * ct])
    c_f = np.array([-sf * st, -cf, -sf * ct])
    c_t = np.array([cf * ct, zero, -cf * st])
    c_ft = np.array([-sf * ct, zero, sf * st])
    c_tt = np.array([-cf * st, zero, -cf * ct])
    s_c = np.array([sf, cf * st, zero])
    c_dot = c_f * wf + c_t * wt
    s_c_dot = np.array([-c_dot[1], c_dot[0], zero])
    s_s_c = np.array([-c[0], sf, zero])
    # d2c/dphi2 = -c
    curvature = -c * wf**2 + 2.0 * c_ft * (wf * wt) + c_tt * wt**2 + 2.0 * wp * s_c_dot + wp**2 * s_s_c
    return _HeadingAxis(
        c=c,
        d_roll=c_f,
        d_pitch=c_t,
        d_yaw=s_c,
        rate=c_dot + wp * s_c,
        curvature=curvature,
        cos_roll=cf,
        cos_yaw=np.cos(euler_rad[2]),
        sin_yaw=np.sin(euler_rad[2]),
    )


def _roll_pitch(heading_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch ``(N,)`` that point the thrust axis along the unit ``(3, N)`` axis given
    in the heading frame."""
    c = heading_axis
    return np.arcsin(np.clip(-c[1], -1.0, 1.0)), np.arctan2(c[0], c[2])


def _unit_or_up(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(3, N)`` unit vectors along ``vec`` (straight up where it vanishes) and ``(N,)`` norms."""
    norm = _norm(vec)
    has_direction = norm > 1e-9
    unit = np.where(has_direction, vec / np.where(has_direction, norm, 1.0), _E3)
    return unit, norm


def _cone_axis(axis: np.ndarray, cos_max: float) -> np.ndarray:
    """Unit ``(3, N)`` axes tilted no more than ``acos(cos_max)``, keeping their azimuth.

    An axis out of the cone with no horizontal part points down; it is set straight up.
    """
    h_norm = np.hypot(axis[0], axis[1])
    has_azimuth = h_norm > _TINY
    scale = math.sqrt(1.0 - cos_max**2) / np.where(has_azimuth, h_norm, 1.0)
    cone = np.where(
        has_azimuth, np.array([axis[0] * scale, axis[1] * scale, np.full_like(scale, cos_max)]), _E3
    )
    return np.where(axis[2] < cos_max, cone, axis)


def _free_fall(
    pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s: float, drag_per_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact step of ``r'' = -g e3 - c r'``: new position and velocity, ``(3, k)`` each."""
    gravity = -GRAVITY_M_S2 * _E3
    if drag_per_s == 0.0:
        return pos_m + vel_m_s * dt_s + 0.5 * gravity * dt_s**2, vel_m_s + gravity * dt_s
    decay = math.exp(-drag_per_s * dt_s)
    terminal = gravity / drag_per_s
    new_pos = pos_m + terminal * dt_s + (vel_m_s - terminal) * ((1.0 - decay) / drag_per_s)
    return new_pos, terminal + (vel_m_s - terminal) * decay


def _open_loop_accel(vel_m_s: np.ndarray, drag_per_s: float) -> np.ndarray:
    """``(3, N)`` acceleration of a disarmed vehicle, m/s^2."""
    return -GRAVITY_M_S2 * _E3 - drag_per_s * vel_m_s


def _contact(z_m: np.ndarray, accel_free_m_s2: np.ndarray, friction: float) -> tuple[np.ndarray, np.ndarray]:
    """Which vehicles the ground presses, and which of those it also holds: ``(N,)`` bool each.

    Args:
        z_m: ``(N,)`` heights.
        accel_free_m_s2: ``(3, N)`` acceleration without the ground's reaction.
        friction: the airframe's ground friction.
    """
    pressed = (z_m <= 0.0) & (accel_free_m_s2[2] <= 0.0)
    sideways = np.hypot(accel_free_m_s2[0], accel_free_m_s2[1])
    return pressed, pressed & (sideways <= -friction * accel_free_m_s2[2])


def _ground_reaction(vec: np.ndarray, pressed: np.ndarray, held: np.ndarray) -> np.ndarray:
    """``(3, N)`` acceleration or jerk with the ground's reaction: no sinking, no sliding."""
    out = vec.copy()
    out[2, pressed] = 0.0
    out[:2, held] = 0.0
    return out


def _land(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    accel_free_m_s2: np.ndarray,
    friction: float,
    start_pos_m: np.ndarray,
) -> np.ndarray:
    """Apply ground contact in place to ``(3, N)`` positions and velocities after a step.

    Args:
        pos_m, vel_m_s: the step's result, changed in place.
        accel_free_m_s2: ``(3, N)`` acceleration without the ground's reaction.
        friction: the airframe's ground friction.
        start_pos_m: ``(3, N)`` positions before the step.

    Returns:
        ``(N,)`` bool, the vehicles the ground holds (the caller sets them level).
    """
    below = pos_m[2] <= 0.0
    pos_m[2, below] = 0.0
    vel_m_s[2, below] = np.maximum(vel_m_s[2, below], 0.0)
    pressed, held = _contact(pos_m[2], accel_free_m_s2, friction)
    vel_m_s[2, pressed] = 0.0
    vel_m_s[:2, held] = 0.0
    # a vehicle held through the whole step has not crept within it either
    stayed = held & (start_pos_m[2] <= 0.0)
    pos_m[:2, stayed] = start_pos_m[:2, stayed]
    return held


def _check_dt(dt_s: float) -> float:
    dt_s = float(dt_s)
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s}")
    return dt_s


def _commands(
    n: int, setpoint_pos_m, setpoint_vel_m_s, yaw_setpoint_rad, active
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A step's arguments checked and laid out: ``(3, N)``, ``(3, N)``, ``(N,)``, ``(N,)`` bool."""
    return (
        _rows(setpoint_pos_m, n, 3, "setpoint_pos_m").T,
        _rows(setpoint_vel_m_s, n, 3, "setpoint_vel_m_s").T,
        _rows(yaw_setpoint_rad, n, None, "yaw_setpoint_rad"),
        np.broadcast_to(np.asarray(active, dtype=bool), (n,)),
    )


def _spawn(index, n: int, pos_m, yaw_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For reset: indices ``(k,)``, positions ``(3, k)`` not below ground, yaw ``(k,)`` and
    ``(k,)`` bool airborne."""
    idx = _indices(index, n)
    pos = np.array(np.broadcast_to(np.asarray(pos_m, dtype=float), (idx.size, 3))).T
    pos[2] = np.maximum(pos[2], 0.0)
    yaw = _wrap_rad(np.array(np.broadcast_to(np.asarray(yaw_rad, dtype=float), (idx.size,))))
    return idx, pos, yaw, pos[2] > 0.0


# ---------------------------------------------------------------------------------------------
# the 14-state model


class QuadrotorFleet14:
    """The paper's 14-state quadcopters under exact input-state feedback linearization.

    Vehicles start at the origin, on the ground, disarmed; place them with :meth:`reset`.

    Attributes (live views of one packed state, updated in place by :meth:`step`; writing
    into them, or assigning whole arrays, changes the state):
        pos_m: ``(N, 3)`` position, map frame, metres.
        vel_m_s: ``(N, 3)`` velocity, m/s.
        euler_rad: ``(N, 3)`` roll phi, pitch theta, yaw psi (ZYX, body z up, yaw from east).
        euler_rate_rad_s: ``(N, 3)`` their rates, rad/s.
        thrust_n: ``(N,)`` thrust ``p``, newtons.
        thrust_rate_n_s: ``(N,)`` ``p'``, N/s.
        gains_k: ``(N, 4)`` each vehicle's ``k1..k4``.
    """

    def __init__(self, n_vehicles: int, airframe: Airframe, gains_k: np.ndarray) -> None:
        """
        Args:
            n_vehicles: ``N``.
            airframe: shared by every vehicle.
            gains_k: ``(N, 4)`` (or ``(4,)`` for all) ``k1..k4`` of each vehicle's law.
        """
        self.n = int(n_vehicles)
        self.airframe = airframe
        self.gains_k = _gain_rows(gains_k, self.n)
        self._k = np.ascontiguousarray(self.gains_k.T)
        self._x = np.zeros((_STATE_ROWS, self.n))
        self._armed = np.zeros(self.n, dtype=bool)

    # -- state views -----------------------------------------------------------------------

    @property
    def pos_m(self) -> np.ndarray:
        return self._x[_POS].T

    @pos_m.setter
    def pos_m(self, value: np.ndarray) -> None:
        self._x[_POS] = np.asarray(value, dtype=float).T

    @property
    def vel_m_s(self) -> np.ndarray:
        return self._x[_VEL].T

    @vel_m_s.setter
    def vel_m_s(self, value: np.ndarray) -> None:
        self._x[_VEL] = np.asarray(value, dtype=float).T

    @property
    def euler_rad(self) -> np.ndarray:
        return self._x[_EULER].T

    @euler_rad.setter
    def euler_rad(self, value: np.ndarray) -> None:
        self._x[_EULER] = np.asarray(value, dtype=float).T

    @property
    def euler_rate_rad_s(self) -> np.ndarray:
        return self._x[_EULER_RATE].T

    @euler_rate_rad_s.setter
    def euler_rate_rad_s(self, value: np.ndarray) -> None:
        self._x[_EULER_RATE] = np.asarray(value, dtype=float).T

    @property
    def thrust_n(self) -> np.ndarray:
        return self._x[_THRUST]

    @thrust_n.setter
    def thrust_n(self, value: np.ndarray) -> None:
        self._x[_THRUST] = value

    @property
    def thrust_rate_n_s(self) -> np.ndarray:
        return self._x[_THRUST_RATE]

    @thrust_rate_n_s.setter
    def thrust_rate_n_s(self, value: np.ndarray) -> None:
        self._x[_THRUST_RATE] = value

    # -- derived quantities ----------------------------------------------------------------

    def _free_accel(self) -> np.ndarray:
        """``(3, N)`` acceleration without the ground's reaction."""
        axis = _heading_axis(self._x[_EULER], self._x[_EULER_RATE])
        powered = self._x[_THRUST] / self.airframe.mass_kg * axis.to_map(axis.c) - GRAVITY_M_S2 * _E3
        coasting = _open_loop_accel(self._x[_VEL], self.airframe.drag_per_s)
        return np.where(self._armed, powered, coasting)

    def accel_m_s2(self) -> np.ndarray:
        """``(N, 3)`` acceleration ``r''``, m/s^2, with the ground's reaction."""
        free = self._free_accel()
        contact = _contact(self._x[2], free, self.airframe.ground_friction)
        return _ground_reaction(free, *contact).T

    def jerk_m_s3(self) -> np.ndarray:
        """``(N, 3)`` jerk ``r''' = (p'/m) b + (p/m) b'``, m/s^3 (zero where the ground holds)."""
        m = self.airframe.mass_kg
        axis = _heading_axis(self._x[_EULER], self._x[_EULER_RATE])
        jerk = axis.to_map(self._x[_THRUST_RATE] / m * axis.c + self._x[_THRUST] / m * axis.rate)
        contact = _contact(self._x[2], self._free_accel(), self.airframe.ground_friction)
        return _ground_reaction(jerk, *contact).T

    def attitude(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, yaw ``(N,)`` each, radians (the paper's convention, yaw from east)."""
        return self._x[_ROLL].copy(), self._x[_PITCH].copy(), self._x[_YAW].copy()

    def on_ground(self) -> np.ndarray:
        """``(N,)`` bool: touching the ground (``z = 0``)."""
        return self._x[2] <= 0.0

    def reset(self, index, pos_m: np.ndarray, yaw_rad) -> None:
        """Place vehicles at rest and level: on the ground (``z <= 0``) disarmed with no thrust,
        or airborne armed at hover thrust.

        Args:
            index: vehicle index, index array, slice or ``(N,)`` bool mask.
            pos_m: ``(3,)`` or ``(k, 3)`` positions, map frame.
            yaw_rad: scalar or ``(k,)`` yaw from map east.
        """
        idx, pos, yaw, airborne = _spawn(index, self.n, pos_m, yaw_rad)
        x = np.zeros((_STATE_ROWS, idx.size))
        x[_POS] = pos
        x[_YAW] = yaw
        x[_THRUST] = np.where(airborne, self.airframe.weight_n, 0.0)
        self._x[:, idx] = x
        self._armed[idx] = airborne

    # -- stepping --------------------------------------------------------------------------

    def _closed_loop_rate(
        self, x: np.ndarray, setpoint_pos_m: np.ndarray, setpoint_vel_m_s: np.ndarray, yaw_setpoint_rad
    ) -> np.ndarray:
        """``x'`` ``(14, N)`` of the packed state under the linearizing law.

        ``r'''' = (p''/m) b + 2 (p'/m) b' + (p/m) b''`` is set equal to ``v``: a 3x3 system for
        ``[p'', phi'', theta'']`` with columns ``b``, ``(p/m) db/dphi``, ``(p/m) db/dtheta``.
        Those are orthogonal with norms ``1, p/m, (p/m) cos(phi)``, so the solve is three dot
        products, singular only at ``p = 0`` or a roll of 90 degrees. It is done in the heading
        frame, where the thrust axis and its derivatives need no rotation.
        """
        m = self.airframe.mass_kg
        eta, w = x[_EULER], x[_EULER_RATE]
        p, p_rate = x[_THRUST], x[_THRUST_RATE]
        axis = _heading_axis(eta, w)
        accel = p / m * axis.c - GRAVITY_M_S2 * _E3  # e3 is the same in both frames
        jerk = p_rate / m * axis.c + p / m * axis.rate
        pos_error = axis.from_map(setpoint_pos_m - x[_POS])
        vel_error = axis.from_map(x[_VEL] - setpoint_vel_m_s)
        v = _tracking_law(self._k, pos_error, vel_error, accel, jerk)
        yaw_accel = _yaw_law(self.airframe, eta[2], w[2], yaw_setpoint_rad)

        rhs = v - 2.0 * p_rate / m * axis.rate - p / m * (axis.d_yaw * yaw_accel + axis.curvature)
        m_over_p = m / np.maximum(p, _THRUST_FLOOR_FRACTION * self.airframe.weight_n)
        rate = np.empty_like(x)
        rate[_POS] = x[_VEL]
        rate[_VEL] = axis.to_map(accel)
        rate[_EULER] = w
        rate[9] = m_over_p * _dot(axis.d_roll, rhs)
        rate[10] = m_over_p * _dot(axis.d_pitch, rhs) / np.maximum(axis.cos_roll**2, _COS2_FLOOR)
        rate[11] = yaw_accel
        rate[_THRUST] = p_rate
        rate[_THRUST_RATE] = m * _dot(axis.c, rhs)
        return rate

    def _limit(self, x: np.ndarray, active: np.ndarray) -> np.ndarray:
        """``x`` ``(14, N)`` with its active columns clamped to the airframe's limits; a clamped
        quantity stops moving further out (its rate toward the limit is zeroed)."""
        af = self.airframe
        lim = x.copy()
        lim[_THRUST_RATE] = np.clip(lim[_THRUST_RATE], -af.max_thrust_rate_n_s, af.max_thrust_rate_n_s)
        lim[_THRUST] = np.clip(lim[_THRUST], af.min_thrust_n, af.max_thrust_n)
        at_max = (lim[_THRUST] >= af.max_thrust_n) & (lim[_THRUST_RATE] > 0.0)
        at_min = (lim[_THRUST] <= af.min_thrust_n) & (lim[_THRUST_RATE] < 0.0)
        lim[_THRUST_RATE, at_max | at_min] = 0.0
        self._limit_tilt(lim)
        lim[_EULER_RATE] = np.clip(lim[_EULER_RATE], -af.max_angular_rate_rad_s, af.max_angular_rate_rad_s)
        return np.where(active, lim, x)

    def _limit_tilt(self, x: np.ndarray) -> None:
        """In place on ``x`` ``(14, N)``: a tilt beyond the limit is set to the limit (same
        azimuth), and the roll and pitch rates lose their tilt-increasing part."""
        cos_max = math.cos(self.airframe.max_tilt_rad)
        over = np.cos(x[_ROLL]) * np.cos(x[_PITCH]) < cos_max
        if not over.any():
            return
        roll, pitch = x[_ROLL, over], x[_PITCH, over]
        cos_tilt = np.cos(roll) * np.cos(pitch)
        heading_axis = np.array([np.cos(roll) * np.sin(pitch), -np.sin(roll), np.cos(roll) * np.cos(pitch)])
        roll, pitch = _roll_pitch(_cone_axis(heading_axis, cos_max))
        # altitude first, as ArduCopter's attitude controller: keep the thrust's vertical part
        # and give up the horizontal one (a tilted-back thrust vector would otherwise climb)
        floor = self.airframe.min_thrust_n
        x[_THRUST, over] = np.maximum(x[_THRUST, over] * np.maximum(cos_tilt, 0.0) / cos_max, floor)
        # cos(tilt) = c(phi) c(theta) falls at the rate grad . [phi', theta']
        grad = np.array([np.sin(roll) * np.cos(pitch), np.cos(roll) * np.sin(pitch)])
        w = x[_ROLL_PITCH_RATE, over]
        outward = np.maximum((grad * w).sum(axis=0), 0.0) / np.maximum((grad * grad).sum(axis=0), _TINY)
        x[_ROLL, over] = roll
        x[_PITCH, over] = pitch
        x[_ROLL_PITCH_RATE, over] = w - outward * grad

    def step(
        self,
        dt_s: float,
        setpoint_pos_m: np.ndarray,
        setpoint_vel_m_s: np.ndarray,
        yaw_setpoint_rad: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Advance every vehicle by ``dt_s`` seconds, the commands held over the step.

        Args:
            dt_s: step, seconds.
            setpoint_pos_m: ``(N, 3)`` position setpoint ``r_d``, map frame, metres.
            setpoint_vel_m_s: ``(N, 3)`` velocity feed-forward ``v_d``, m/s.
            yaw_setpoint_rad: ``(N,)`` yaw setpoint from map east.
            active: ``(N,)`` bool, armed and under the law; the others have no thrust.
        """
        dt_s = _check_dt(dt_s)
        sp_pos, sp_vel, sp_yaw, active = _commands(
            self.n, setpoint_pos_m, setpoint_vel_m_s, yaw_setpoint_rad, active
        )
        x0 = self._x.copy()
        x0[_THRUST, active] = np.maximum(x0[_THRUST, active], self.airframe.min_thrust_n)

        def rate(x: np.ndarray) -> np.ndarray:
            return self._closed_loop_rate(x, sp_pos, sp_vel, sp_yaw)

        k1 = rate(x0)
        k2 = rate(x0 + 0.5 * dt_s * k1)
        k3 = rate(x0 + 0.5 * dt_s * k2)
        k4 = rate(x0 + dt_s * k3)
        x = self._limit(x0 + dt_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), active)

        coasting = ~active
        if coasting.any():
            pos, vel = _free_fall(x0[_POS, coasting], x0[_VEL, coasting], dt_s, self.airframe.drag_per_s)
            x[:, coasting] = x0[:, coasting]
            x[_POS, coasting] = pos
            x[_VEL, coasting] = vel
            x[_EULER_RATE, coasting] = 0.0
            x[_THRUST, coasting] = 0.0
            x[_THRUST_RATE, coasting] = 0.0
        x[_YAW] = _wrap_rad(x[_YAW])

        self._x[...] = x  # in place: the public views stay live
        self._armed = active.copy()
        x = self._x
        held = _land(x[_POS], x[_VEL], self._free_accel(), self.airframe.ground_friction, x0[_POS])
        x[_ROLL : _PITCH + 1, held] = 0.0
        x[_ROLL_PITCH_RATE, held] = 0.0


# ---------------------------------------------------------------------------------------------
# the 4th-order model


class LinearFleet4:
    """The external dynamics ``r'''' = v`` per axis, stepped exactly while no limit binds.

    The state is ``[r, r', r'', r''']`` per axis; ``r'' + g e3`` is the specific thrust, so the
    thrust is ``m |r'' + g e3|`` and the attitude is the thrust axis' direction with the yaw
    state (which follows the same yaw law as :class:`QuadrotorFleet14`). The acceleration is
    kept where the airframe's thrust and tilt limits allow and the jerk where its thrust-rate
    and angular-rate limits allow (the latter approximately: across the thrust axis ``|r'''|``
    is at most ``|r'' + g e3|`` times the angular-rate limit).

    Vehicles start at the origin, on the ground, disarmed; place them with :meth:`reset`.

    Attributes (live views of the state, updated in place by :meth:`step`):
        pos_m, vel_m_s: ``(N, 3)`` position and velocity, map frame, metres and m/s.
        yaw_rad, yaw_rate_rad_s: ``(N,)`` yaw from map east and its rate.
        gains_k: ``(N, 4)`` each vehicle's ``k1..k4``.
    """

    def __init__(self, n_vehicles: int, airframe: Airframe, gains_k: np.ndarray) -> None:
        """
        Args:
            n_vehicles: ``N``.
            airframe: shared by every vehicle.
            gains_k: ``(N, 4)`` (or ``(4,)`` for all) ``k1..k4`` of each vehicle's law.
        """
        self.n = int(n_vehicles)
        self.airframe = airframe
        self.gains_k = _gain_rows(gains_k, self.n)
        # the feed-forward enters as k3 v_d + k4 r_d = k4 (r_d + (k3/k4) v_d)
        self._lead_s = self.gains_k[:, 2] / self.gains_k[:, 3]
        self._x = np.zeros((4, 3, self.n))  # derivative order, axis, vehicle
        self._x[2, 2] = -GRAVITY_M_S2
        self._yaw = np.zeros((2, self.n))
        self._armed = np.zeros(self.n, dtype=bool)
        rows, group = np.unique(self.gains_k, axis=0, return_inverse=True)
        group = group.ravel()
        self._groups = [(Gains(*row), np.flatnonzero(group == g)) for g, row in enumerate(rows)]
        self._discrete: dict[float, tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]] = {}

    # -- state views -----------------------------------------------------------------------

    @property
    def pos_m(self) -> np.ndarray:
        return self._x[0].T

    @pos_m.setter
    def pos_m(self, value: np.ndarray) -> None:
        self._x[0] = np.asarray(value, dtype=float).T

    @property
    def vel_m_s(self) -> np.ndarray:
        return self._x[1].T

    @vel_m_s.setter
    def vel_m_s(self, value: np.ndarray) -> None:
        self._x[1] = np.asarray(value, dtype=float).T

    @property
    def yaw_rad(self) -> np.ndarray:
        return self._yaw[0]

    @property
    def yaw_rate_rad_s(self) -> np.ndarray:
        return self._yaw[1]

    @property
    def thrust_n(self) -> np.ndarray:
        """``(N,)`` thrust, newtons (zero while disarmed: drag is no thrust)."""
        return np.where(self._armed, self.airframe.mass_kg * _norm(self._x[2] + GRAVITY_M_S2 * _E3), 0.0)

    # -- derived quantities ----------------------------------------------------------------

    def _contact(self) -> tuple[np.ndarray, np.ndarray]:
        return _contact(self._x[0, 2], self._x[2], self.airframe.ground_friction)

    def accel_m_s2(self) -> np.ndarray:
        """``(N, 3)`` acceleration ``r''``, m/s^2, with the ground's reaction."""
        return _ground_reaction(self._x[2], *self._contact()).T

    def jerk_m_s3(self) -> np.ndarray:
        """``(N, 3)`` jerk ``r'''``, m/s^3 (zero where the ground holds)."""
        return _ground_reaction(self._x[3], *self._contact()).T

    def attitude(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, yaw ``(N,)`` each, radians: the thrust axis' direction and the yaw state.

        A disarmed vehicle, or one without thrust, is reported level.
        """
        axis, _ = _unit_or_up(self._x[2] + GRAVITY_M_S2 * _E3)
        axis = np.where(self._armed, axis, _E3)
        roll, pitch = _roll_pitch(_rotate_yaw(axis, np.cos(self._yaw[0]), -np.sin(self._yaw[0])))
        return roll, pitch, self._yaw[0].copy()

    def on_ground(self) -> np.ndarray:
        """``(N,)`` bool: touching the ground (``z = 0``)."""
        return self._x[0, 2] <= 0.0

    def reset(self, index, pos_m: np.ndarray, yaw_rad) -> None:
        """Place vehicles at rest and level: on the ground (``z <= 0``) disarmed with no thrust,
        or airborne armed at hover thrust.

        Args:
            index: vehicle index, index array, slice or ``(N,)`` bool mask.
            pos_m: ``(3,)`` or ``(k, 3)`` positions, map frame.
            yaw_rad: scalar or ``(k,)`` yaw from map east.
        """
        idx, pos, yaw, airborne = _spawn(index, self.n, pos_m, yaw_rad)
        x = np.zeros((4, 3, idx.size))
        x[0] = pos
        x[2, 2] = np.where(airborne, 0.0, -GRAVITY_M_S2)
        self._x[:, :, idx] = x
        self._yaw[:, idx] = np.array([yaw, np.zeros_like(yaw)])
        self._armed[idx] = airborne

    # -- stepping --------------------------------------------------------------------------

    def _discretization(
        self, dt_s: float
    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
        """Per gain group ``Ad (4, 4)``, ``Bd (4,)``; and the yaw loop's ``(2, 2)``, ``(2,)``."""
        if dt_s not in self._discrete:
            per_group = [discretize(gains, dt_s) for gains, _ in self._groups]
            af = self.airframe
            augmented = np.array([[0.0, 1.0, 0.0], [-af.k6, -af.k5, af.k6], [0.0, 0.0, 0.0]])
            phi = scipy.linalg.expm(augmented * dt_s)
            self._discrete[dt_s] = (per_group, phi[:2, :2], phi[:2, 2])
        return self._discrete[dt_s]

    def _limit(self, x: np.ndarray, columns: np.ndarray) -> np.ndarray:
        """``x`` ``(4, 3, N)`` with the given columns' ``r''`` and ``r'''`` within the limits.

        Columns on or beyond a limit are recomputed; the others are returned untouched, so a
        flight that never reaches a limit stays on the exact discretization.
        """
        af = self.airframe
        m = af.mass_kg
        f = x[2] + GRAVITY_M_S2 * _E3
        f_norm = _norm(f)
        along = _dot(x[3], f) / np.maximum(f_norm, _TINY)
        across2 = _dot(x[3], x[3]) - along**2
        bind = columns & (
            (f_norm <= af.min_thrust_n / m)
            | (f_norm >= af.max_thrust_n / m)
            | (f[2] <= math.cos(af.max_tilt_rad) * f_norm)
            | (np.abs(along) > af.max_thrust_rate_n_s / m)
            | (across2 > (f_norm * af.max_angular_rate_rad_s) ** 2)
        )
        if not bind.any():
            return x
        out = x.copy()
        out[2:, :, bind] = self._limited(x[2, :, bind].T, x[3, :, bind].T)
        return out

    def _limited(self, accel_m_s2: np.ndarray, jerk_m_s3: np.ndarray) -> np.ndarray:
        """``(2, 3, k)``: acceleration and jerk ``(3, k)`` moved inside the airframe's limits."""
        af = self.airframe
        m = af.mass_kg
        f_min, f_max = af.min_thrust_n / m, af.max_thrust_n / m
        cos_max, sin_max = math.cos(af.max_tilt_rad), math.sin(af.max_tilt_rad)
        axis, f_norm = _unit_or_up(accel_m_s2 + GRAVITY_M_S2 * _E3)
        axis = _cone_axis(axis, cos_max)
        f_lim = np.clip(f_norm, f_min, f_max)

        along = _dot(jerk_m_s3, axis)
        across = jerk_m_s3 - along * axis
        along = np.clip(along, -af.max_thrust_rate_n_s / m, af.max_thrust_rate_n_s / m)
        tolerance = 1e-9
        along = np.where((f_lim >= f_max * (1 - tolerance)) & (along > 0.0), 0.0, along)
        along = np.where((f_lim <= f_min * (1 + tolerance)) & (along < 0.0), 0.0, along)
        # at the cone's boundary, drop the part of the jerk that tilts the axis further out
        at_tilt = axis[2] <= cos_max + tolerance
        azimuth = axis[:2] / np.maximum(np.hypot(axis[0], axis[1]), _TINY)
        outward = np.array([azimuth[0] * cos_max, azimuth[1] * cos_max, np.full_like(f_lim, -sin_max)])
        across = across - np.where(at_tilt, np.maximum(_dot(across, outward), 0.0), 0.0) * outward
        across_max = f_lim * af.max_angular_rate_rad_s
        across = across * np.minimum(1.0, across_max / np.maximum(_norm(across), _TINY))
        return np.array([f_lim * axis - GRAVITY_M_S2 * _E3, along * axis + across])

    def _advance(self, x0: np.ndarray, effective_sp: np.ndarray, per_group: list) -> np.ndarray:
        """Exact step of every axis of ``x0`` ``(4, 3, N)`` towards ``effective_sp`` ``(3, N)``."""
        if len(self._groups) == 1:
            ad, bd = per_group[0]
            return (ad @ x0.reshape(4, -1)).reshape(x0.shape) + bd[:, None, None] * effective_sp
        x = np.empty_like(x0)
        for (ad, bd), (_, idx) in zip(per_group, self._groups, strict=True):
            sub, sub_sp = x0[:, :, idx], effective_sp[:, idx]
            x[:, :, idx] = (ad @ sub.reshape(4, -1)).reshape(sub.shape) + bd[:, None, None] * sub_sp
        return x

    def step(
        self,
        dt_s: float,
        setpoint_pos_m: np.ndarray,
        setpoint_vel_m_s: np.ndarray,
        yaw_setpoint_rad: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Advance every vehicle by ``dt_s`` seconds, the commands held over the step.

        Args:
            dt_s: step, seconds.
            setpoint_pos_m: ``(N, 3)`` position setpoint ``r_d``, map frame, metres.
            setpoint_vel_m_s: ``(N, 3)`` velocity feed-forward ``v_d``, m/s.
            yaw_setpoint_rad: ``(N,)`` yaw setpoint from map east.
            active: ``(N,)`` bool, armed and under the law; the others have no thrust.
        """
        dt_s = _check_dt(dt_s)
        sp_pos, sp_vel, sp_yaw, active = _commands(
            self.n, setpoint_pos_m, setpoint_vel_m_s, yaw_setpoint_rad, active
        )
        per_group, yaw_ad, yaw_bd = self._discretization(dt_s)
        # a vehicle armed this step starts from idle thrust; the others are within limits already
        x0 = self._limit(self._x, active & ~self._armed)
        x = self._limit(self._advance(x0, sp_pos + self._lead_s * sp_vel, per_group), active)

        yaw_sp = self._yaw[0] - _wrap_rad(self._yaw[0] - sp_yaw)
        yaw = yaw_ad @ self._yaw + yaw_bd[:, None] * yaw_sp
        max_rate = self.airframe.max_angular_rate_rad_s
        yaw[1] = np.clip(yaw[1], -max_rate, max_rate)

        coasting = ~active
        if coasting.any():
            af = self.airframe
            pos, vel = _free_fall(self._x[0, :, coasting].T, self._x[1, :, coasting].T, dt_s, af.drag_per_s)
            accel = _open_loop_accel(vel, af.drag_per_s)
            x[:, :, coasting] = np.array([pos, vel, accel, -af.drag_per_s * accel])
            yaw[:, coasting] = [self._yaw[0, coasting], np.zeros(int(coasting.sum()))]
        yaw[0] = _wrap_rad(yaw[0])

        start_pos = self._x[0].copy()
        self._x[...], self._yaw[...] = x, yaw  # in place: the public views stay live
        self._armed = active.copy()
        x = self._x
        held = _land(x[0], x[1], x[2], self.airframe.ground_friction, start_pos)
        x[2:, :2, held] = 0.0


# ---------------------------------------------------------------------------------------------
# the battery


class Battery:
    """Every vehicle's pack: current from thrust, consumed charge, voltage, remaining charge.

    Current is ``idle + hover * (thrust / weight)^1.5``, the second part only while armed;
    the open-circuit voltage falls linearly from 4.2 V a cell when full to 3.3 V when empty,
    and sags by ``current * resistance``.

    Attributes (all ``(N,)``):
        current_a: pack current over the last step, amperes.
        voltage_v: terminal voltage, volts.
        consumed_mah: charge drawn since full, mAh.
        remaining_pct: charge left, percent of capacity (0..100).
    """

    FULL_CELL_V = 4.2
    EMPTY_CELL_V = 3.3

    def __init__(self, n_vehicles: int, airframe: Airframe) -> None:
        self.n = int(n_vehicles)
        self.airframe = airframe
        self.current_a = np.zeros(self.n)
        self.consumed_mah = np.zeros(self.n)
        self.remaining_pct = np.full(self.n, 100.0)
        self.voltage_v = self._open_circuit_v(self.remaining_pct)

    def _open_circuit_v(self, remaining_pct: np.ndarray) -> np.ndarray:
        span = self.FULL_CELL_V - self.EMPTY_CELL_V
        return self.airframe.battery_cells * (self.EMPTY_CELL_V + span * np.asarray(remaining_pct) / 100.0)

    def reset(self, index) -> None:
        """Fit full packs to the indexed vehicles (index, index array, slice or bool mask)."""
        self.current_a[index] = 0.0
        self.consumed_mah[index] = 0.0
        self.remaining_pct[index] = 100.0
        self.voltage_v[index] = self._open_circuit_v(100.0)

    def step(self, dt_s: float, thrust_n: np.ndarray, armed: np.ndarray) -> None:
        """Draw ``dt_s`` seconds of current.

        Args:
            dt_s: seconds.
            thrust_n: ``(N,)`` thrust, newtons.
            armed: ``(N,)`` bool, motors running.
        """
        dt_s = _check_dt(dt_s)
        af = self.airframe
        load = np.maximum(_rows(thrust_n, self.n, None, "thrust_n"), 0.0) / af.weight_n
        armed = np.broadcast_to(np.asarray(armed, dtype=bool), (self.n,))
        self.current_a = af.idle_current_a + np.where(armed, af.hover_current_a * load**1.5, 0.0)
        self.consumed_mah = self.consumed_mah + self.current_a * dt_s / 3.6  # A s -> mAh
        self.remaining_pct = np.clip(100.0 * (1.0 - self.consumed_mah / af.battery_capacity_mah), 0.0, 100.0)
        self.voltage_v = self._open_circuit_v(self.remaining_pct) - self.current_a * af.battery_resistance_ohm
