"""The MAVLink messages every simulated vehicle reports, built on demand from the fleet's state.

One builder per message id (HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD, POSITION_TARGET_LOCAL_NED, BATTERY_STATUS,
EXTENDED_SYS_STATE, HOME_POSITION, AUTOPILOT_VERSION), in MAVLink's frames (NED, FRD) and units.
What is sent when is :mod:`sitl.telemetry`'s; the state stepped is :mod:`sitl.simulator`'s.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fleet import frames
from sitl.autopilot import FS_FENCE, FS_GCS, FS_GUIDED_TIMEOUT, GUIDED, TARGET_NONE

if TYPE_CHECKING:
    from sitl.simulator import FleetSim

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


class VehicleMessages:
    """The message builders of every vehicle of one :class:`~sitl.simulator.FleetSim`.

    Args:
        sim: the simulated fleet, read when a message is built.
    """

    def __init__(self, sim: FleetSim) -> None:
        self.sim = sim
        self._table = self._builders()
        self._view = None

    def invalidate(self) -> None:
        """Forget the converted quantities of :meth:`view`: the fleet has stepped."""
        self._view = None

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
        """HEARTBEAT: quadrotor, ArduPilot, mode flags, the custom mode and the system state."""
        ap = self.sim.autopilot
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
        """SYS_STATUS: sensor bits (fence and pre-arm included), pack mV, cA and percent."""
        b = self.sim.battery
        fence_on = self.sim.params.value(v, "FENCE_ENABLE") != 0
        present = SENSORS | FENCE_SENSOR | PREARM_SENSOR
        enabled = SENSORS | (FENCE_SENSOR if fence_on else 0) | PREARM_SENSOR
        health = SENSORS | (0 if self.sim.autopilot.fence_breached[v] else FENCE_SENSOR)
        if self.sim.armable(v):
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
        """SYSTEM_TIME: Unix time of the simulation clock, µs, and time since boot, ms."""
        return M.MAVLink_system_time_message(
            int((self.sim.boot_unix_s + self.sim.time_s) * 1e6), self.sim.time_boot_ms
        )

    def view(self) -> dict[str, list]:
        """Every vehicle's telemetry quantities in MAVLink's frames and units, converted once a
        step for the whole fleet (per-message conversion costs more than building the message)."""
        if self._view is None:
            dyn = self.sim.dynamics
            h = self.sim.home
            lat, lon, alt = frames.map_to_global(dyn.pos_m, h.latitude_deg, h.longitude_deg, h.altitude_m)
            roll, pitch, yaw = dyn.attitude()
            r, p, y = frames.attitude_map_to_ned(roll, pitch, yaw)
            rates = getattr(dyn, "euler_rate_rad_s", None)
            frd = np.zeros((self.sim.n, 3)) if rates is None else rates * np.array([1.0, -1.0, -1.0])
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
        """GPS_RAW_INT: a 3-D fix at the vehicle, degE7 and mm, ground speed cm/s, course cdeg."""
        lat, lon, alt = self._global(v)
        vel = self.sim.dynamics.vel_m_s[v]
        ground_speed = int(math.hypot(vel[0], vel[1]) * 100)
        course = int(math.degrees(math.atan2(vel[0], vel[1])) % 360 * 100)
        return M.MAVLink_gps_raw_int_message(
            int((self.sim.boot_unix_s + self.sim.time_s) * 1e6),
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
        """ATTITUDE: roll, pitch, yaw (NED, rad) and body rates (FRD, rad/s)."""
        view = self.view()
        r, p, y = view["att"][v]
        # body rates: small-angle map from the paper's Euler rates (FLU -> FRD flips y and z)
        wx, wy, wz = view["rates"][v]
        return M.MAVLink_attitude_message(self.sim.time_boot_ms, r, p, y, wx, wy, wz)

    def local_position_ned(self, v: int):
        """LOCAL_POSITION_NED: position (m) and velocity (m/s), NED from home."""
        view = self.view()
        return M.MAVLink_local_position_ned_message(
            self.sim.time_boot_ms, *view["pos_ned"][v], *view["vel_ned"][v]
        )

    def global_position_int(self, v: int):
        """GLOBAL_POSITION_INT: degE7, mm (MSL and above home), cm/s NED, heading cdeg."""
        view = self.view()
        vn, ve, vd = (int(c * 100) for c in view["vel_ned"][v])
        hdg = round(math.degrees(view["att"][v][2]) % 360 * 100) % 36000
        return M.MAVLink_global_position_int_message(
            self.sim.time_boot_ms,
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
        """VFR_HUD: speeds m/s, heading deg, throttle percent, altitude m MSL, climb m/s."""
        vel = self.sim.dynamics.vel_m_s[v]
        speed = float(math.hypot(vel[0], vel[1]))
        yaw = self.view()["att"][v][2]
        throttle = int(
            min(max(float(self.sim.dynamics.thrust_n[v]) / self.sim.airframe.max_thrust_n * 100, 0.0), 100.0)
        )
        alt = float(self.sim.home.altitude_m + self.sim.dynamics.pos_m[v, 2])
        return M.MAVLink_vfr_hud_message(
            speed, speed, int(math.degrees(yaw) % 360), throttle, alt, float(vel[2])
        )

    def position_target_local_ned(self, v: int):
        """POSITION_TARGET_LOCAL_NED: the guided target (NED, m and m/s, yaw rad); None unless armed in GUIDED."""
        ap = self.sim.autopilot
        if not (ap.armed[v] and ap.mode[v] == GUIDED):
            return None
        # the target as received (what the vehicle is flying to), not the shaped carrot
        streaming = ap.target_kind[v] != TARGET_NONE and not ap.failsafe[v] & FS_GUIDED_TIMEOUT
        pos = frames.map_to_ned_xyz(*(ap.target_pos[v] if streaming else ap.setpoint[v]).tolist())
        vel = frames.map_to_ned_xyz(*(ap.target_vel[v] if streaming else ap.setpoint_vel[v]).tolist())
        yaw = frames.yaw_map_to_ned_float(float(ap.yaw_setpoint[v]))
        mask = (
            M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        return M.MAVLink_position_target_local_ned_message(
            self.sim.time_boot_ms,
            M.MAV_FRAME_LOCAL_NED,
            mask,
            *pos,
            *vel,
            0.0,
            0.0,
            0.0,
            yaw,
            0.0,
        )

    def battery_status(self, v: int):
        """BATTERY_STATUS: cell mV, pack cA, consumed mAh and percent remaining."""
        b = self.sim.battery
        cells = int(self.sim.airframe.battery_cells)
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
        """EXTENDED_SYS_STATE: the landed state."""
        return M.MAVLink_extended_sys_state_message(
            M.MAV_VTOL_STATE_UNDEFINED, int(self.sim.autopilot.landed_state[v])
        )

    def home_position(self, v: int):
        """HOME_POSITION: home, degE7 and mm MSL, at the local origin."""
        h = self.sim.home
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
            int((self.sim.boot_unix_s + self.sim.time_s) * 1e6),
        )

    def autopilot_version(self, v: int):
        """AUTOPILOT_VERSION: capabilities, ArduCopter's version number and the agent id as uid."""
        uid = int(self.sim.fleet.vehicles[v].agent_id)
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5740, uid, [0] * 18
        )
