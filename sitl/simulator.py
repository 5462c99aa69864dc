"""The simulated fleet: dynamics, autopilot, battery, parameters and telemetry streams of every
vehicle, stepped together at a fixed rate. No sockets here (see :mod:`sitl.server`); the
messages the vehicles report are built by :mod:`sitl.messages`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fleet import frames
from fleet.fleetfile import Fleet
from sitl.airframe import Airframe
from sitl.autopilot import Autopilot
from sitl.battery import Battery
from sitl.linear import LinearFleet4
from sitl.messages import VehicleMessages
from sitl.params import ParamTable
from sitl.quadrotor import QuadrotorFleet14
from sitl.telemetry import Streams

PHYSICS = ("quad14", "linear4")


class FleetSim:
    """Every vehicle of a fleet file, simulated.

    Args:
        fleet: the loaded fleet file (vehicles, spawn, home, gains by role).
        physics: ``"quad14"`` (the paper's 14-state model under feedback linearization) or
            ``"linear4"`` (its 4th-order external dynamics, cheaper).
        rate_hz: the physics rate.
        speedup: the simulation's speed factor (reported in SIM_SPEEDUP).
        airframe: the vehicles' airframe; its tilt limit follows ANGLE_MAX.
    """

    def __init__(
        self,
        fleet: Fleet,
        physics: str = "quad14",
        rate_hz: float = 100.0,
        speedup: float = 1.0,
        airframe: Airframe | None = None,
    ) -> None:
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}")
        self.fleet = fleet
        self.n = fleet.network.n_agents
        self.dt_s = 1.0 / rate_hz
        self.time_s = 0.0
        self.boot_unix_s = time.time()
        sysids = np.array([v.system_id for v in fleet.vehicles], dtype=np.int64)
        self.system_ids = sysids
        self.params = ParamTable(self.n, sysids, speedup)
        self.airframe = airframe or Airframe(
            max_tilt_rad=math.radians(self.params.value(0, "ANGLE_MAX") / 100.0)
        )
        gains = np.empty((self.n, 4))
        n_lead = fleet.network.n_boundary + 1
        gains[:n_lead] = fleet.mission.leader_gains.as_array()
        gains[n_lead:] = fleet.mission.follower_gains.as_array()
        self.gains_k = gains
        self._zero_vel = np.zeros((self.n, 3))
        model = QuadrotorFleet14 if physics == "quad14" else LinearFleet4
        self.dynamics = model(self.n, self.airframe, gains)
        spawn = fleet.spawn_positions()
        spawn[:, 2] = 0.0  # vehicles wait on the ground at their spawn cells
        self.spawn_m = spawn
        # vehicles face north (MAVLink yaw 0) on the ground, as a freshly booted copter
        north = float(frames.yaw_ned_to_map(0.0))
        self.dynamics.reset(np.arange(self.n), spawn, np.full(self.n, north))
        self.battery = Battery(self.n, self.airframe)
        self.autopilot = Autopilot(self.n, self.params)
        self.autopilot.hold[:] = spawn
        self.autopilot.setpoint[:] = spawn
        self.autopilot.yaw_setpoint[:] = north
        self.streams = Streams(self.n)
        self.home = fleet.world.home
        self.messages = VehicleMessages(self)

    # ---------------------------------------------------------------------------- physics

    def step(self) -> None:
        """Advance every vehicle by one physics step."""
        dyn = self.dynamics
        ap = self.autopilot
        active = ap.armed & ~ap.land_complete  # landed: motors at spin-min, no lift
        # velocity and acceleration feed-forward folded into the position the law sees:
        # k4 (r_d' - r) - k3 r' - k2 r'' with r_d' = r_d + (k3 v_d + k2 a_d) / k4
        k = self.gains_k
        target = ap.setpoint + (k[:, 2:3] * ap.setpoint_vel + k[:, 1:2] * ap.setpoint_acc) / k[:, 3:4]
        dyn.step(self.dt_s, target, self._zero_vel, ap.yaw_setpoint, active)
        self.battery.step(self.dt_s, dyn.thrust_n, active)
        self.time_s += self.dt_s
        self.messages.invalidate()
        ap.step(self.time_s, self.dt_s, dyn.pos_m, dyn.vel_m_s, dyn.on_ground())

    def armable(self, v: int) -> bool:
        """Whether the pre-arm checks would pass now (mode aside)."""
        ap = self.autopilot
        failure = ap.prearm_failure(v, self.dynamics.pos_m[v], float(self.battery.voltage_v[v]))
        return not ap.armed[v] and not failure

    @property
    def time_boot_ms(self) -> int:
        """Simulated milliseconds since boot, wrapped to 32 bits as MAVLink carries them."""
        return int(self.time_s * 1000) & 0xFFFFFFFF

    def build(self, msg_id: int, v: int):
        """The message ``msg_id`` of vehicle ``v`` now, or None when it has nothing to say."""
        return self.messages.build(msg_id, v)
