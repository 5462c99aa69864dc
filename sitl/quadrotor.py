"""The paper's 14-state quadcopter fleet (:class:`QuadrotorFleet14`): position, velocity,
Euler angles and rates, thrust and its rate, under the exact input-state feedback linearization,
integrated with RK4 and clamped to the airframe's limits after every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.airframe import GRAVITY_M_S2, Airframe
from sitl.fleetargs import check_dt, gain_rows, spawn, step_commands
from sitl.ground import free_fall, ground_contact, ground_reaction, land, open_loop_accel
from sitl.vecmath import E3, TINY, col_dot, cone_axis, roll_pitch, rotate_yaw, wrap_rad

# Below these the input solve uses a floor instead of thrust and cos(roll)^2; they are reached
# only inside an RK4 stage of a vehicle whose state the limits clamp anyway (or a disarmed one).
_THRUST_FLOOR_FRACTION = 1e-3
_COS2_FLOOR = 1e-6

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
    return -airframe.k5 * yaw_rate_rad_s - airframe.k6 * wrap_rad(yaw_rad - yaw_setpoint_rad)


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
        return rotate_yaw(vec, self.cos_yaw, self.sin_yaw)

    def from_map(self, vec: np.ndarray) -> np.ndarray:
        return rotate_yaw(vec, self.cos_yaw, -self.sin_yaw)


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
        self.gains_k = gain_rows(gains_k, self.n)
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
        powered = self._x[_THRUST] / self.airframe.mass_kg * axis.to_map(axis.c) - GRAVITY_M_S2 * E3
        coasting = open_loop_accel(self._x[_VEL], self.airframe.drag_per_s)
        return np.where(self._armed, powered, coasting)

    def accel_m_s2(self) -> np.ndarray:
        """``(N, 3)`` acceleration ``r''``, m/s^2, with the ground's reaction."""
        free = self._free_accel()
        contact = ground_contact(self._x[2], free, self.airframe.ground_friction)
        return ground_reaction(free, *contact).T

    def jerk_m_s3(self) -> np.ndarray:
        """``(N, 3)`` jerk ``r''' = (p'/m) b + (p/m) b'``, m/s^3 (zero where the ground holds)."""
        m = self.airframe.mass_kg
        axis = _heading_axis(self._x[_EULER], self._x[_EULER_RATE])
        jerk = axis.to_map(self._x[_THRUST_RATE] / m * axis.c + self._x[_THRUST] / m * axis.rate)
        contact = ground_contact(self._x[2], self._free_accel(), self.airframe.ground_friction)
        return ground_reaction(jerk, *contact).T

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
        idx, pos, yaw, airborne = spawn(index, self.n, pos_m, yaw_rad)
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
        accel = p / m * axis.c - GRAVITY_M_S2 * E3  # e3 is the same in both frames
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
        rate[9] = m_over_p * col_dot(axis.d_roll, rhs)
        rate[10] = m_over_p * col_dot(axis.d_pitch, rhs) / np.maximum(axis.cos_roll**2, _COS2_FLOOR)
        rate[11] = yaw_accel
        rate[_THRUST] = p_rate
        rate[_THRUST_RATE] = m * col_dot(axis.c, rhs)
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
        roll, pitch = roll_pitch(cone_axis(heading_axis, cos_max))
        # altitude first, as ArduCopter's attitude controller: keep the thrust's vertical part
        # and give up the horizontal one (a tilted-back thrust vector would otherwise climb)
        floor = self.airframe.min_thrust_n
        x[_THRUST, over] = np.maximum(x[_THRUST, over] * np.maximum(cos_tilt, 0.0) / cos_max, floor)
        # cos(tilt) = c(phi) c(theta) falls at the rate grad . [phi', theta']
        grad = np.array([np.sin(roll) * np.cos(pitch), np.cos(roll) * np.sin(pitch)])
        w = x[_ROLL_PITCH_RATE, over]
        outward = np.maximum((grad * w).sum(axis=0), 0.0) / np.maximum((grad * grad).sum(axis=0), TINY)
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
        dt_s = check_dt(dt_s)
        sp_pos, sp_vel, sp_yaw, active = step_commands(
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
            pos, vel = free_fall(x0[_POS, coasting], x0[_VEL, coasting], dt_s, self.airframe.drag_per_s)
            x[:, coasting] = x0[:, coasting]
            x[_POS, coasting] = pos
            x[_VEL, coasting] = vel
            x[_EULER_RATE, coasting] = 0.0
            x[_THRUST, coasting] = 0.0
            x[_THRUST_RATE, coasting] = 0.0
        x[_YAW] = wrap_rad(x[_YAW])

        self._x[...] = x  # in place: the public views stay live
        self._armed = active.copy()
        x = self._x
        held = land(x[_POS], x[_VEL], self._free_accel(), self.airframe.ground_friction, x0[_POS])
        x[_ROLL : _PITCH + 1, held] = 0.0
        x[_ROLL_PITCH_RATE, held] = 0.0
