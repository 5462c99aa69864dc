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

The models live in their own modules (:mod:`sitl.quadrotor`, :mod:`sitl.linear`,
:mod:`sitl.battery`, :mod:`sitl.airframe`, with the helpers they share in :mod:`sitl.vecmath`,
:mod:`sitl.ground` and :mod:`sitl.fleetargs`); this module gathers their public names.
"""

from __future__ import annotations

from sitl.airframe import GRAVITY_M_S2, Airframe
from sitl.battery import Battery
from sitl.linear import LinearFleet4
from sitl.quadrotor import QuadrotorFleet14

__all__ = ["GRAVITY_M_S2", "Airframe", "Battery", "LinearFleet4", "QuadrotorFleet14"]
