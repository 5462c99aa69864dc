"""The 4th-order stand-in fleet (:class:`LinearFleet4`): the external dynamics ``r'''' = v``
per axis, stepped by the exact zero-order-hold discretization while no airframe limit binds.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from covernet.gains import Gains, discretize
from sitl.airframe import GRAVITY_M_S2, Airframe
from sitl.fleetargs import check_dt, gain_rows, spawn, step_commands
from sitl.ground import free_fall, ground_contact, ground_reaction, land, open_loop_accel
from sitl.vecmath import E3, TINY, col_dot, col_norm, cone_axis, roll_pitch, rotate_yaw, unit_or_up, wrap_rad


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
        self.gains_k = gain_rows(gains_k, self.n)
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
        return np.where(self._armed, self.airframe.mass_kg * col_norm(self._x[2] + GRAVITY_M_S2 * E3), 0.0)

    # -- derived quantities ----------------------------------------------------------------

    def _contact(self) -> tuple[np.ndarray, np.ndarray]:
        return ground_contact(self._x[0, 2], self._x[2], self.airframe.ground_friction)

    def accel_m_s2(self) -> np.ndarray:
        """``(N, 3)`` acceleration ``r''``, m/s^2, with the ground's reaction."""
        return ground_reaction(self._x[2], *self._contact()).T

    def jerk_m_s3(self) -> np.ndarray:
        """``(N, 3)`` jerk ``r'''``, m/s^3 (zero where the ground holds)."""
        return ground_reaction(self._x[3], *self._contact()).T

    def attitude(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, yaw ``(N,)`` each, radians: the thrust axis' direction and the yaw state.

        A disarmed vehicle, or one without thrust, is reported level.
        """
        axis, _ = unit_or_up(self._x[2] + GRAVITY_M_S2 * E3)
        axis = np.where(self._armed, axis, E3)
        roll, pitch = roll_pitch(rotate_yaw(axis, np.cos(self._yaw[0]), -np.sin(self._yaw[0])))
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
        idx, pos, yaw, airborne = spawn(index, self.n, pos_m, yaw_rad)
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
        f = x[2] + GRAVITY_M_S2 * E3
        f_norm = col_norm(f)
        along = col_dot(x[3], f) / np.maximum(f_norm, TINY)
        across2 = col_dot(x[3], x[3]) - along**2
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
        axis, f_norm = unit_or_up(accel_m_s2 + GRAVITY_M_S2 * E3)
        axis = cone_axis(axis, cos_max)
        f_lim = np.clip(f_norm, f_min, f_max)

        along = col_dot(jerk_m_s3, axis)
        across = jerk_m_s3 - along * axis
        along = np.clip(along, -af.max_thrust_rate_n_s / m, af.max_thrust_rate_n_s / m)
        tolerance = 1e-9
        along = np.where((f_lim >= f_max * (1 - tolerance)) & (along > 0.0), 0.0, along)
        along = np.where((f_lim <= f_min * (1 + tolerance)) & (along < 0.0), 0.0, along)
        # at the cone's boundary, drop the part of the jerk that tilts the axis further out
        at_tilt = axis[2] <= cos_max + tolerance
        azimuth = axis[:2] / np.maximum(np.hypot(axis[0], axis[1]), TINY)
        outward = np.array([azimuth[0] * cos_max, azimuth[1] * cos_max, np.full_like(f_lim, -sin_max)])
        across = across - np.where(at_tilt, np.maximum(col_dot(across, outward), 0.0), 0.0) * outward
        across_max = f_lim * af.max_angular_rate_rad_s
        across = across * np.minimum(1.0, across_max / np.maximum(col_norm(across), TINY))
        return np.array([f_lim * axis - GRAVITY_M_S2 * E3, along * axis + across])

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
        dt_s = check_dt(dt_s)
        sp_pos, sp_vel, sp_yaw, active = step_commands(
            self.n, setpoint_pos_m, setpoint_vel_m_s, yaw_setpoint_rad, active
        )
        per_group, yaw_ad, yaw_bd = self._discretization(dt_s)
        # a vehicle armed this step starts from idle thrust; the others are within limits already
        x0 = self._limit(self._x, active & ~self._armed)
        x = self._limit(self._advance(x0, sp_pos + self._lead_s * sp_vel, per_group), active)

        yaw_sp = self._yaw[0] - wrap_rad(self._yaw[0] - sp_yaw)
        yaw = yaw_ad @ self._yaw + yaw_bd[:, None] * yaw_sp
        max_rate = self.airframe.max_angular_rate_rad_s
        yaw[1] = np.clip(yaw[1], -max_rate, max_rate)

        coasting = ~active
        if coasting.any():
            af = self.airframe
            pos, vel = free_fall(self._x[0, :, coasting].T, self._x[1, :, coasting].T, dt_s, af.drag_per_s)
            accel = open_loop_accel(vel, af.drag_per_s)
            x[:, :, coasting] = np.array([pos, vel, accel, -af.drag_per_s * accel])
            yaw[:, coasting] = [self._yaw[0, coasting], np.zeros(int(coasting.sum()))]
        yaw[0] = wrap_rad(yaw[0])

        start_pos = self._x[0].copy()
        self._x[...], self._yaw[...] = x, yaw  # in place: the public views stay live
        self._armed = active.copy()
        x = self._x
        held = land(x[0], x[1], x[2], self.airframe.ground_friction, start_pos)
        x[2:, :2, held] = 0.0
