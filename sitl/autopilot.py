"""ArduCopter-like autopilot logic for a whole fleet: modes, arming, takeoff, landing, RTL,
guided setpoints and failsafes.

Commands arrive one vehicle at a time (:meth:`Autopilot.arm`, :meth:`Autopilot.set_mode`, ...)
and answer a MAV_RESULT with an optional STATUSTEXT; the per-tick logic (:meth:`Autopilot.step`)
runs vectorized over every vehicle and produces the setpoints the dynamics track. Positions are
in the map frame (x east, y north, z up, metres, home at the origin); no I/O happens here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from covernet.shaping import shape
from fleet.states import CopterMode
from sitl.answers import ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED, Answer
from sitl.geofence import breaches, fence_on, inside_fence
from sitl.params import ParamTable

# plain ints: numpy compares an array or its scalar with an IntEnum 50x slower (12 us a time)
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, BRAKE = (
    int(CopterMode[m]) for m in ("STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")
)

#: The modes the sitl flies (AUTO is known, for refusing to arm in it, but not flown).
SUPPORTED = (STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, BRAKE)
MODE_NAMES = {m: CopterMode(m).name for m in SUPPORTED}
SUPPORTED_MODES = frozenset(MODE_NAMES)
#: ArduCopter refuses to arm in these (MAVSDK and MAVProxy were seen to rely on it).
NO_ARM_MODES = frozenset({LAND, RTL, AUTO, BRAKE})

ON_GROUND = mavlink2.MAV_LANDED_STATE_ON_GROUND
IN_AIR = mavlink2.MAV_LANDED_STATE_IN_AIR
TAKEOFF = mavlink2.MAV_LANDED_STATE_TAKEOFF
LANDING = mavlink2.MAV_LANDED_STATE_LANDING

#: Guided target kinds.
TARGET_NONE, TARGET_POSITION, TARGET_VELOCITY, TARGET_POS_VEL = 0, 1, 2, 3
#: RTL phases.
RTL_CLIMB, RTL_RETURN, RTL_LOITER, RTL_DESCEND = 0, 1, 2, 3

#: Failsafe bits (reported in SYS_STATUS and the gcs).
FS_GCS = 1
FS_FENCE = 2
FS_GUIDED_TIMEOUT = 4

#: Force-disarm magic number of MAV_CMD_COMPONENT_ARM_DISARM param2.
FORCE_DISARM = 21196
#: A vehicle this close to the ground counts as touching it, metres.
GROUND_M = 0.05
LAND_DETECT_S = 0.5  # on the ground this long (armed, not taking off): landed
#: Largest accepted coordinate of a guided target, metres.
MAX_TARGET_M = 10_000.0


class Autopilot:
    """Mode logic and setpoints of N vehicles.

    Args:
        n_vehicles: N.
        params: the vehicles' parameters (read at every step, so PARAM_SET takes effect at once).
    """

    def __init__(self, n_vehicles: int, params: ParamTable) -> None:
        n = n_vehicles
        self.n = n
        self.params = params
        self.mode = np.full(n, STABILIZE, dtype=np.int64)
        self.armed = np.zeros(n, dtype=bool)
        self.landed_state = np.full(n, ON_GROUND, dtype=np.int64)
        self.setpoint = np.zeros((n, 3))
        self.setpoint_vel = np.zeros((n, 3))
        self.setpoint_acc = np.zeros((n, 3))
        self.yaw_setpoint = np.zeros(n)
        self.hold = np.zeros((n, 3))
        self.target_kind = np.zeros(n, dtype=np.int64)
        self.target_pos = np.zeros((n, 3))
        self.target_vel = np.zeros((n, 3))
        self.target_time = np.zeros(n)
        self.target_yaw_rate = np.zeros(n)
        self.taking_off = np.zeros(n, dtype=bool)
        # ArduCopter's land_complete: armed on the ground, motors at spin-min until a takeoff
        # (GUIDED ignores position targets meanwhile); set again by the landing detector
        self.land_complete = np.ones(n, dtype=bool)
        self.takeoff_alt = np.zeros(n)
        self.rtl_phase = np.zeros(n, dtype=np.int64)
        self.rtl_loiter_until = np.zeros(n)
        self.landed_since = np.zeros(n)
        self.gcs_heartbeat_time = np.full(n, -np.inf)
        self.failsafe = np.zeros(n, dtype=np.int64)
        self.fence_breached = np.zeros(n, dtype=bool)
        self.time_s = 0.0
        self.events: list[tuple[int, int, str]] = []  # (vehicle, severity, text) to report

    # ----------------------------------------------------------------------------- helpers

    def _say(self, vehicle: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self.events.append((vehicle, severity, text))

    def drain_events(self) -> list[tuple[int, int, str]]:
        """STATUSTEXT lines raised since the last call."""
        out, self.events = self.events, []
        return out

    def airborne(self, pos_m: np.ndarray) -> np.ndarray:
        return pos_m[:, 2] > GROUND_M

    def _enter(self, vehicle: int, mode: int, pos: np.ndarray) -> None:
        """Switch a vehicle's mode, setting up what the new mode holds."""
        self.mode[vehicle] = mode
        self.hold[vehicle] = pos
        self.setpoint[vehicle] = pos
        self.setpoint_vel[vehicle] = 0.0
        if mode == GUIDED:
            self.target_kind[vehicle] = TARGET_NONE
        if mode != GUIDED:
            self.taking_off[vehicle] = False
        if mode == RTL:
            self.rtl_phase[vehicle] = RTL_CLIMB
        self.failsafe[vehicle] &= ~FS_GUIDED_TIMEOUT

    # ---------------------------------------------------------------------------- commands

    def set_mode(self, vehicle: int, mode: int, pos: np.ndarray) -> Answer:
        """MAV_CMD_DO_SET_MODE / SET_MODE with an ArduCopter custom mode number."""
        mode = int(mode)
        if mode not in SUPPORTED_MODES:
            return Answer(
                FAILED,
                f"Mode change to {mode} failed: not available in this simulator",
                mavlink2.MAV_SEVERITY_WARNING,
            )
        if self.mode[vehicle] == mode:
            return Answer(ACCEPTED)  # as ArduCopter: the same mode again changes nothing
        self._enter(vehicle, mode, pos)
        return Answer(ACCEPTED)

    def arm(self, vehicle: int, pos: np.ndarray, battery_v: float, force: bool = False) -> Answer:
        """Arm with ArduCopter's pre-arm checks (skipped with ARMING_CHECK = 0 or force)."""
        if self.armed[vehicle]:
            return Answer(ACCEPTED)
        if self.mode[vehicle] in NO_ARM_MODES:
            name = MODE_NAMES.get(int(self.mode[vehicle]), str(self.mode[vehicle]))
            return Answer(FAILED, f"Arm: Mode not armable ({name})", mavlink2.MAV_SEVERITY_CRITICAL)
        checks = self.params.value(vehicle, "ARMING_CHECK") != 0 and not force
        failure = self.prearm_failure(vehicle, pos, battery_v) if checks else ""
        if failure:
            return Answer(FAILED, f"PreArm: {failure}", mavlink2.MAV_SEVERITY_CRITICAL)
        self.armed[vehicle] = True
        self.landed_since[vehicle] = self.time_s
        self.hold[vehicle] = pos
        self.setpoint[vehicle] = pos
        self.setpoint_vel[vehicle] = 0.0
        self.target_kind[vehicle] = TARGET_NONE
        self._say(vehicle, "Arming motors")
        return Answer(ACCEPTED)

    def prearm_failure(self, vehicle: int, pos: np.ndarray, battery_v: float) -> str:
        """Why the pre-arm checks fail now (empty when they pass), mode aside."""
        if pos[2] > GROUND_M:
            return "vehicle is not on the ground"
        if battery_v < self.params.value(vehicle, "BATT_LOW_VOLT"):
            return f"Battery below minimum arming voltage ({battery_v:.1f} V)"
        if self.fence_breached[vehicle]:
            return "vehicle outside fence"
        return ""

    def disarm(self, vehicle: int, pos: np.ndarray, force: bool = False) -> Answer:
        """Disarm: on the ground, or anywhere with the force code."""
        if not self.armed[vehicle]:
            return Answer(ACCEPTED)
        if pos[2] > GROUND_M and not force:
            return Answer(DENIED, "Disarm: vehicle is flying (use force)", mavlink2.MAV_SEVERITY_WARNING)
        self._disarm(vehicle)
        return Answer(ACCEPTED)

    def _disarm(self, vehicle: int) -> None:
        self.armed[vehicle] = False
        self.taking_off[vehicle] = False
        self.land_complete[vehicle] = True
        self.target_kind[vehicle] = TARGET_NONE
        self._say(vehicle, "Disarming motors")

    def takeoff(self, vehicle: int, altitude_m: float, pos: np.ndarray) -> Answer:
        """MAV_CMD_NAV_TAKEOFF: only armed, landed, in GUIDED, to an altitude above."""
        if not math.isfinite(altitude_m):
            return Answer(DENIED, "Takeoff: altitude is not a number", mavlink2.MAV_SEVERITY_WARNING)
        if not self.armed[vehicle]:
            return Answer(TEMPORARILY_REJECTED, "Takeoff: not armed", mavlink2.MAV_SEVERITY_WARNING)
        if self.mode[vehicle] != GUIDED:
            return Answer(TEMPORARILY_REJECTED, "Takeoff: only in GUIDED", mavlink2.MAV_SEVERITY_WARNING)
        if pos[2] > GROUND_M or self.taking_off[vehicle]:
            return Answer(TEMPORARILY_REJECTED, "Takeoff: already flying", mavlink2.MAV_SEVERITY_WARNING)
        if altitude_m <= pos[2] + 0.5:
            return Answer(
                DENIED,
                f"Takeoff: target altitude {altitude_m:.1f} m is not above the vehicle",
                mavlink2.MAV_SEVERITY_WARNING,
            )
        fence_alt = self.params.value(vehicle, "FENCE_ALT_MAX")
        if fence_on(self.params, vehicle, 1) and altitude_m > fence_alt:
            return Answer(
                DENIED,
                f"Takeoff: {altitude_m:.1f} m is above the fence ({fence_alt:.0f} m)",
                mavlink2.MAV_SEVERITY_WARNING,
            )
        self.taking_off[vehicle] = True
        self.land_complete[vehicle] = False
        self.takeoff_alt[vehicle] = altitude_m
        self.hold[vehicle] = pos
        self.setpoint[vehicle] = pos
        self.target_kind[vehicle] = TARGET_NONE
        self._say(vehicle, f"Takeoff to {altitude_m:.1f} m")
        return Answer(ACCEPTED)

    def land(self, vehicle: int, pos: np.ndarray) -> Answer:
        """MAV_CMD_NAV_LAND: descend where the vehicle is."""
        if self.mode[vehicle] != LAND:
            self._enter(vehicle, LAND, pos)
        return Answer(ACCEPTED)

    def rtl(self, vehicle: int, pos: np.ndarray) -> Answer:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        if self.mode[vehicle] != RTL:
            self._enter(vehicle, RTL, pos)
        return Answer(ACCEPTED)

    def enable_fence(self, vehicle: int, enable: bool) -> Answer:
        """MAV_CMD_DO_FENCE_ENABLE."""
        self.params.values["FENCE_ENABLE"][vehicle] = 1.0 if enable else 0.0
        return Answer(ACCEPTED)

    def guided_target(
        self,
        vehicle: int,
        pos_m: Sequence[float] | None,
        vel_m_s: Sequence[float] | None,
        yaw_rad: float | None,
        yaw_rate_rad_s: float | None,
    ) -> str:
        """A SET_POSITION_TARGET_LOCAL_NED, already in the map frame (``pos_m``, ``vel_m_s``: 3
        floats each, or None).

        Returns:
            Empty when taken, else why it was refused (not in GUIDED, not armed, not finite,
            too far). Targets beyond an enabled fence are pulled inside it, as ArduCopter's
            fence avoidance does.
        """
        if self.mode[vehicle] != GUIDED:
            return "not in GUIDED"
        if not self.armed[vehicle]:
            return "not armed"
        if pos_m is None and vel_m_s is None:
            return "neither position nor velocity given"
        # plain floats: a message's few numbers cost less than their numpy calls
        pos_m = None if pos_m is None else [float(c) for c in pos_m]
        vel_m_s = None if vel_m_s is None else [float(c) for c in vel_m_s]
        for v in (pos_m, vel_m_s):
            if v is not None and not all(math.isfinite(x) and abs(x) <= MAX_TARGET_M for x in v):
                return "target not finite or out of range"
        for v in (yaw_rad, yaw_rate_rad_s):
            if v is not None and not math.isfinite(v):
                return "yaw not finite"
        if pos_m is not None:
            pos_m = inside_fence(self.params, vehicle, pos_m)
        self.taking_off[vehicle] = False
        previous = int(self.target_kind[vehicle])
        if pos_m is not None and vel_m_s is not None:
            self.target_kind[vehicle] = TARGET_POS_VEL
        elif pos_m is not None:
            self.target_kind[vehicle] = TARGET_POSITION
        else:
            self.target_kind[vehicle] = TARGET_VELOCITY
            if previous != TARGET_VELOCITY or self.failsafe[vehicle] & FS_GUIDED_TIMEOUT:
                # velocity control starts from where the vehicle is being held
                self.target_pos[vehicle] = self.setpoint[vehicle]
        if pos_m is not None:
            self.target_pos[vehicle] = pos_m
        self.target_vel[vehicle] = 0.0 if vel_m_s is None else vel_m_s
        if yaw_rad is not None:
            self.yaw_setpoint[vehicle] = yaw_rad
        self.target_yaw_rate[vehicle] = 0.0 if yaw_rate_rad_s is None else yaw_rate_rad_s
        self.target_time[vehicle] = self.time_s
        if self.failsafe[vehicle] & FS_GUIDED_TIMEOUT:
            self.failsafe[vehicle] &= ~FS_GUIDED_TIMEOUT
            self._say(vehicle, "Guided setpoints resumed")
        return ""

    def gcs_heartbeat(self, vehicle: int) -> None:
        self.gcs_heartbeat_time[vehicle] = self.time_s
        if self.failsafe[vehicle] & FS_GCS:
            self.failsafe[vehicle] &= ~FS_GCS
            self._say(vehicle, "GCS Failsafe Cleared")

    # ------------------------------------------------------------------------------- step

    def step(
        self, time_s: float, dt_s: float, pos: np.ndarray, vel: np.ndarray, on_ground: np.ndarray
    ) -> None:
        """Advance the mode logic by one physics step and update :attr:`setpoint`.

        Args:
            time_s: simulation time after this step, seconds.
            dt_s: the step.
            pos, vel: ``(N, 3)`` the vehicles' map positions and velocities.
            on_ground: ``(N,)`` which vehicles rest on the ground.
        """
        self.time_s = time_s
        p = self.params
        armed = self.armed
        self.setpoint_acc[:] = 0.0
        self._failsafes(pos)
        speed_xy = p["WPNAV_SPEED"] / 100.0
        speed_up = p["WPNAV_SPEED_UP"] / 100.0

        guided = armed & (self.mode == GUIDED)
        # takeoff: climb at WPNAV_SPEED_UP to the target altitude, then hold there
        climbing = guided & self.taking_off
        if climbing.any():
            sp = self.setpoint[climbing]
            sp[:, :2] = self.hold[climbing, :2]
            sp[:, 2] = np.minimum(sp[:, 2] + speed_up[climbing] * dt_s, self.takeoff_alt[climbing])
            self.setpoint[climbing] = sp
            self.setpoint_vel[climbing] = 0.0
            done = climbing & (np.abs(pos[:, 2] - self.takeoff_alt) < 0.1)
            for v in np.flatnonzero(done):
                self.taking_off[v] = False
                self.hold[v] = self.setpoint[v]
                self._say(int(v), f"Takeoff complete at {pos[v, 2]:.1f} m")
        streaming = guided & ~self.taking_off & (self.target_kind != TARGET_NONE)
        stale = streaming & (time_s - self.target_time > p["GUID_TIMEOUT"])
        for v in np.flatnonzero(stale & ((self.failsafe & FS_GUIDED_TIMEOUT) == 0)):
            self.failsafe[v] |= FS_GUIDED_TIMEOUT
            self.hold[v] = pos[v]
            self._say(int(v), "Guided setpoint timeout: holding position", mavlink2.MAV_SEVERITY_WARNING)
        live = streaming & ~stale
        kind = self.target_kind
        by_pos = live & ((kind == TARGET_POSITION) | (kind == TARGET_POS_VEL))
        if by_pos.any():
            feed = np.where((kind[by_pos] == TARGET_POS_VEL)[:, None], self.target_vel[by_pos], 0.0)
            self._shape(by_pos, self.target_pos[by_pos], feed, dt_s)
        by_vel = live & (kind == TARGET_VELOCITY)
        if by_vel.any():
            self.target_pos[by_vel] += self.target_vel[by_vel] * dt_s
            for v in np.flatnonzero(by_vel):
                self.target_pos[v] = inside_fence(self.params, int(v), self.target_pos[v])
            self.setpoint[by_vel] = self.target_pos[by_vel]
            self.setpoint_vel[by_vel] = self.target_vel[by_vel]
        self.yaw_setpoint[live] += self.target_yaw_rate[live] * dt_s
        holding = (
            armed & ~(climbing | live) & np.isin(self.mode, (GUIDED, LOITER, BRAKE, ALT_HOLD, STABILIZE))
        )
        self.setpoint[holding] = self.hold[holding]
        self.setpoint_vel[holding] = 0.0

        self._rtl(armed & (self.mode == RTL), pos, dt_s, speed_xy, speed_up)
        self._descend(
            armed & ((self.mode == LAND) | ((self.mode == RTL) & (self.rtl_phase == RTL_DESCEND))), pos, dt_s
        )
        self._landing_detector(pos, on_ground)

    def _shape(self, rows: np.ndarray, target: np.ndarray, feed_vel: np.ndarray, dt_s: float) -> None:
        """Move the setpoint of ``rows`` towards ``target`` as ArduCopter's position controller
        shapes a guided target: a square-root controller limited to WPNAV_SPEED (horizontal),
        WPNAV_SPEED_UP/DN (vertical) and WPNAV_ACCEL, so the tracking law is never asked for
        more than the airframe can give. WPNAV_ACCEL = 0 hands the raw target to the law.
        """
        p = self.params
        nxt, vel, acc = shape(
            self.setpoint[rows],
            self.setpoint_vel[rows],
            target,
            feed_vel,
            dt_s,
            p["WPNAV_SPEED"][rows] / 100.0,
            p["WPNAV_SPEED_UP"][rows] / 100.0,
            p["WPNAV_SPEED_DN"][rows] / 100.0,
            p["WPNAV_ACCEL"][rows] / 100.0,
        )
        self.setpoint[rows] = nxt
        self.setpoint_vel[rows] = vel
        self.setpoint_acc[rows] = acc

    def _rtl(
        self, rtl: np.ndarray, pos: np.ndarray, dt_s: float, speed_xy: np.ndarray, speed_up: np.ndarray
    ) -> None:
        if not rtl.any():
            return
        p = self.params
        rtl_alt = p["RTL_ALT"] / 100.0
        for v in np.flatnonzero(rtl):
            phase = self.rtl_phase[v]
            sp = self.setpoint[v]
            self.setpoint_vel[v] = 0.0
            if phase == RTL_CLIMB:
                target_alt = max(rtl_alt[v], pos[v, 2])
                if fence_on(p, int(v), 1):
                    target_alt = min(
                        target_alt, p.value(int(v), "FENCE_ALT_MAX") - p.value(int(v), "FENCE_MARGIN")
                    )
                self.takeoff_alt[v] = target_alt
                sp[:2] = self.hold[v, :2]
                sp[2] = min(max(sp[2], pos[v, 2] - 1.0) + speed_up[v] * dt_s, target_alt)
                if pos[v, 2] >= target_alt - 0.2:
                    self.rtl_phase[v] = RTL_RETURN
            elif phase == RTL_RETURN:
                step = speed_xy[v] * dt_s
                offset = -sp[:2]
                dist = float(np.hypot(*offset))
                sp[:2] = 0.0 if dist <= step else sp[:2] + offset * (step / dist)
                sp[2] = self.takeoff_alt[v]
                if dist <= step and float(np.hypot(*pos[v, :2])) < 0.5:
                    self.rtl_phase[v] = RTL_LOITER
                    self.rtl_loiter_until[v] = self.time_s + p.value(int(v), "RTL_LOIT_TIME") / 1000.0
            elif phase == RTL_LOITER:
                if self.time_s >= self.rtl_loiter_until[v]:
                    self.rtl_phase[v] = RTL_DESCEND
                    self.hold[v] = np.array([0.0, 0.0, sp[2]])
            self.setpoint[v] = sp

    def _descend(self, landing: np.ndarray, pos: np.ndarray, dt_s: float) -> None:
        if not landing.any():
            return
        p = self.params
        low = p["LAND_ALT_LOW"][landing] / 100.0
        fast = p["WPNAV_SPEED_DN"][landing] / 100.0
        slow = p["LAND_SPEED"][landing] / 100.0
        z = pos[landing, 2]
        speed = np.where(z > low, fast, slow)
        sp = self.setpoint[landing]
        sp[:, :2] = self.hold[landing, :2]
        # the carrot stays within a metre below the vehicle, so touching down does not wind it up
        sp[:, 2] = np.maximum(np.minimum(sp[:, 2], z) - speed * dt_s, z - 1.0)
        self.setpoint[landing] = sp
        self.setpoint_vel[landing] = 0.0
        self.setpoint_vel[landing, 2] = -speed

    def _landing_detector(self, pos: np.ndarray, on_ground: np.ndarray) -> None:
        armed = self.armed
        p = self.params
        down = armed & on_ground & ~self.taking_off
        self.landed_since[~down] = self.time_s
        landed_for = self.time_s - self.landed_since
        self.land_complete |= down & (landed_for > LAND_DETECT_S)
        # LAND and RTL disarm a second after touching down; otherwise after DISARM_DELAY
        done_landing = down & ((self.mode == LAND) | (self.mode == RTL)) & (landed_for > 1.0)
        idle = down & (p["DISARM_DELAY"] > 0) & (landed_for > p["DISARM_DELAY"])
        for v in np.flatnonzero(done_landing | idle):
            self._say(int(v), "Landed" if done_landing[v] else "Auto disarm: landed")
            self._disarm(int(v))
            self.hold[v] = pos[v]
        state = np.full(self.n, IN_AIR, dtype=np.int64)
        state[on_ground | ~self.armed | self.land_complete] = ON_GROUND
        state[self.armed & self.taking_off] = TAKEOFF
        descending = (
            self.armed
            & ~on_ground
            & ((self.mode == LAND) | ((self.mode == RTL) & (self.rtl_phase == RTL_DESCEND)))
        )
        state[descending] = LANDING
        airborne_disarmed = ~self.armed & (pos[:, 2] > GROUND_M)
        state[airborne_disarmed] = IN_AIR
        self.landed_state = state

    def _failsafes(self, pos: np.ndarray) -> None:
        p = self.params
        flying = self.armed & (pos[:, 2] > GROUND_M)
        # GCS heartbeat loss: only once a GCS has been heard, and only when enabled
        heard = np.isfinite(self.gcs_heartbeat_time)
        lost = (
            flying
            & heard
            & (p["FS_GCS_ENABLE"] > 0)
            & (self.time_s - self.gcs_heartbeat_time > p["FS_GCS_TIMEOUT"])
        )
        for v in np.flatnonzero(lost & ((self.failsafe & FS_GCS) == 0)):
            self.failsafe[v] |= FS_GCS
            action = LAND if int(p.value(int(v), "FS_GCS_ENABLE")) == 5 else RTL
            self._say(int(v), f"GCS Failsafe: {MODE_NAMES[action]}", mavlink2.MAV_SEVERITY_CRITICAL)
            if self.mode[v] not in (LAND, action):
                self._enter(int(v), action, pos[v])
        # geofence: maximum altitude and a circle around home
        alt_out, circle_out = breaches(p, pos)
        breach = alt_out | circle_out
        for v in np.flatnonzero(breach & ~self.fence_breached):
            self.failsafe[v] |= FS_FENCE
            what = "altitude" if alt_out[v] else "circle"
            action = int(p.value(int(v), "FENCE_ACTION"))
            text = f"Fence breach ({what})"
            if flying[v] and action != 0:
                home_dist = float(np.hypot(pos[v, 0], pos[v, 1]))
                new_mode = {1: RTL if home_dist > 5.0 else LAND, 2: LAND, 4: BRAKE}.get(action, RTL)
                if new_mode == RTL and self.mode[v] == RTL:
                    new_mode = LAND  # breached while returning: land
                if self.mode[v] != new_mode:
                    self._enter(int(v), new_mode, pos[v])
                text += f": {MODE_NAMES[new_mode]}"
            self._say(int(v), text, mavlink2.MAV_SEVERITY_CRITICAL)
        for v in np.flatnonzero(~breach & self.fence_breached):
            self.failsafe[v] &= ~FS_FENCE
            self._say(int(v), "Fence breach cleared")
        self.fence_breached = breach
