"""The simulated fleet: dynamics, autopilot, battery, parameters and telemetry of every vehicle,
stepped together at a fixed rate. No sockets here (see :mod:`sitl.server`).
"""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from fleet.fleetfile import Fleet
from sitl.autopilot import FS_FENCE, FS_GCS, FS_GUIDED_TIMEOUT, GUIDED, TARGET_NONE, Autopilot
from sitl.dynamics import Airframe, Battery, LinearFleet4, QuadrotorFleet14
from sitl.params import ParamTable
from sitl.telemetry import Streams

M = mavlink2

#: Sensors reported present, enabled and healthy in SYS_STATUS.
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_AHRS
)
FENCE_SENSOR = M.MAV_SYS_STATUS_GEOFENCE
#: ArduPilot's "pre-arm checks pass" bit, which MAVSDK reads as ``is_armable``.
PREARM_SENSOR = M.MAV_SYS_STATUS_PREARM_CHECK

#: AUTOPILOT_VERSION capabilities.
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
)
#: Reported flight software version: ArduCopter 4.5.7, official release.
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255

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
        self._table = self._builders()
        self._view = None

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
        self._view = None
        ap.step(self.time_s, self.dt_s, dyn.pos_m, dyn.vel_m_s, dyn.on_ground())

    def armable(self, v: int) -> bool:
        """Whether the pre-arm checks would pass now (mode aside)."""
        ap = self.autopilot
        failure = ap.prearm_failure(v, self.dynamics.pos_m[v], float(self.battery.voltage_v[v]))
        return not ap.armed[v] and not failure

    @property
    def time_boot_ms(self) -> int:
        return int(self.time_s * 1000) & 0xFFFFFFFF

    # -------------------------------------------------------------------------- telemetry

    def build(self, msg_id: int, v: int):
        """The message ``msg_id`` of vehicle ``v`` now, or None when it has nothing to say."""
        builder = self._table.get(msg_id)
        return None if builder is None else builder(v)

    def _builders(self) -> dict:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }

    def heartbeat(self, v: int):
        ap = self.autopilot
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.mode[v] == GUIDED:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed[v]:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafe[v] & (FS_GCS | FS_FENCE):
            status = M.MAV_STATE_CRITICAL
        elif ap.armed[v]:
            status = M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(ap.mode[v]), status, 3
        )

    def sys_status(self, v: int):
        b = self.battery
        fence_on = self.params.value(v, "FENCE_ENABLE") != 0
        present = SENSORS | FENCE_SENSOR | PREARM_SENSOR
        enabled = SENSORS | (FENCE_SENSOR if fence_on else 0) | PREARM_SENSOR
        health = SENSORS | (0 if self.autopilot.fence_breached[v] else FENCE_SENSOR)
        if self.armable(v):
            health |= PREARM_SENSOR
        return M.MAVLink_sys_status_message(
            present,
            enabled,
            health,
            250,
            int(b.voltage_v[v] * 1000),
            int(b.current_a[v] * 100),
            round(b.remaining_pct[v]),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def system_time(self, v: int):
        return M.MAVLink_system_time_message(int((self.boot_unix_s + self.time_s) * 1e6), self.time_boot_ms)

    def view(self) -> dict[str, list]:
        """Every vehicle's telemetry quantities in MAVLink's frames and units, converted once a
        step for the whole fleet (per-message conversion costs more than building the message)."""
        if self._view is None:
            dyn = self.dynamics
            h = self.home
            lat, lon, alt = frames.map_to_global(dyn.pos_m, h.latitude_deg, h.longitude_deg, h.altitude_m)
            roll, pitch, yaw = dyn.attitude()
            r, p, y = frames.attitude_map_to_ned(roll, pitch, yaw)
            rates = getattr(dyn, "euler_rate_rad_s", None)
            frd = np.zeros((self.n, 3)) if rates is None else rates * np.array([1.0, -1.0, -1.0])
            self._view = {
                "pos_ned": frames.map_to_ned(dyn.pos_m).tolist(),
                "vel_ned": frames.map_to_ned(dyn.vel_m_s).tolist(),
                "lat_e7": np.round(lat * 1e7).astype(np.int64).tolist(),
                "lon_e7": np.round(lon * 1e7).astype(np.int64).tolist(),
                "alt_mm": np.round(alt * 1000).astype(np.int64).tolist(),
                "rel_mm": np.round(dyn.pos_m[:, 2] * 1000).astype(np.int64).tolist(),
                "att": np.column_stack([r, p, y]).tolist(),
                "rates": frd.tolist(),
            }
        return self._view

    def _global(self, v: int) -> tuple[int, int, int]:
        view = self.view()
        return view["lat_e7"][v], view["lon_e7"][v], view["alt_mm"][v]

    def gps_raw_int(self, v: int):
        lat, lon, alt = self._global(v)
        vel = self.dynamics.vel_m_s[v]
        ground_speed = int(math.hypot(vel[0], vel[1]) * 100)
        course = int(math.degrees(math.atan2(vel[0], vel[1])) % 360 * 100)
        return M.MAVLink_gps_raw_int_message(
            int((self.boot_unix_s + self.time_s) * 1e6),
            M.GPS_FIX_TYPE_3D_FIX,
            lat,
            lon,
            alt,
            80,
            120,
            ground_speed,
            course,
            16,
        )

    def attitude(self, v: int):
        view = self.view()
        r, p, y = view["att"][v]
        # body rates: small-angle map from the paper's Euler rates (FLU -> FRD flips y and z)
        wx, wy, wz = view["rates"][v]
        return M.MAVLink_attitude_message(self.time_boot_ms, r, p, y, wx, wy, wz)

    def local_position_ned(self, v: int):
        view = self.view()
        return M.MAVLink_local_position_ned_message(
            self.time_boot_ms, *view["pos_ned"][v], *view["vel_ned"][v]
        )

    def global_position_int(self, v: int):
        view = self.view()
        vn, ve, vd = (int(c * 100) for c in view["vel_ned"][v])
        hdg = round(math.degrees(view["att"][v][2]) % 360 * 100) % 36000
        return M.MAVLink_global_position_int_message(
            self.time_boot_ms,
            view["lat_e7"][v],
            view["lon_e7"][v],
            view["alt_mm"][v],
            view["rel_mm"][v],
            vn,
            ve,
            vd,
            hdg,
        )

    def vfr_hud(self, v: int):
        vel = self.dynamics.vel_m_s[v]
        speed = float(math.hypot(vel[0], vel[1]))
        yaw = self.view()["att"][v][2]
        throttle = int(np.clip(self.dynamics.thrust_n[v] / self.airframe.max_thrust_n * 100, 0, 100))
        alt = float(self.home.altitude_m + self.dynamics.pos_m[v, 2])
        return M.MAVLink_vfr_hud_message(
            speed, speed, int(math.degrees(yaw) % 360), throttle, alt, float(vel[2])
        )

    def position_target_local_ned(self, v: int):
        ap = self.autopilot
        if not (ap.armed[v] and ap.mode[v] == GUIDED):
            return None
        # the target as received (what the vehicle is flying to), not the shaped carrot
        streaming = ap.target_kind[v] != TARGET_NONE and not ap.failsafe[v] & FS_GUIDED_TIMEOUT
        pos = frames.map_to_ned(ap.target_pos[v] if streaming else ap.setpoint[v])
        vel = frames.map_to_ned(ap.target_vel[v] if streaming else ap.setpoint_vel[v])
        yaw = float(frames.yaw_map_to_ned(ap.yaw_setpoint[v]))
        mask = (
            M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        return M.MAVLink_position_target_local_ned_message(
            self.time_boot_ms,
            M.MAV_FRAME_LOCAL_NED,
            mask,
            *(float(c) for c in pos),
            *(float(c) for c in vel),
            0.0,
            0.0,
            0.0,
            yaw,
            0.0,
        )

    def battery_status(self, v: int):
        b = self.battery
        cells = int(self.airframe.battery_cells)
        per_cell = int(b.voltage_v[v] / cells * 1000)
        voltages = [per_cell] * cells + [65535] * (10 - cells)
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            int(b.current_a[v] * 100),
            int(b.consumed_mah[v]),
            -1,
            round(b.remaining_pct[v]),
        )

    def extended_sys_state(self, v: int):
        return M.MAVLink_extended_sys_state_message(
            M.MAV_VTOL_STATE_UNDEFINED, int(self.autopilot.landed_state[v])
        )

    def home_position(self, v: int):
        h = self.home
        return M.MAVLink_home_position_message(
            round(h.latitude_deg * 1e7),
            round(h.longitude_deg * 1e7),
            round(h.altitude_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int((self.boot_unix_s + self.time_s) * 1e6),
        )

    def autopilot_version(self, v: int):
        uid = int(self.fleet.vehicles[v].agent_id)
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5740, uid, [0] * 18
        )
