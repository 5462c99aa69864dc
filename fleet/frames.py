"""Frame conversion, in exactly one place.

* **map**: the coverage math's frame — x east, y north, z up, metres, origin at home.
* **NED**: MAVLink's ``LOCAL_NED`` — x north, y east, z down, metres, origin at home.
* **WGS-84**: latitude and longitude in degrees, altitude above mean sea level in metres,
  from home by a local flat-earth tangent plane (exact to millimetres over kilometres).
* **attitude**: the paper's Euler angles (roll phi, pitch theta, yaw psi; ZYX, body x forward,
  z up, yaw measured from map east) against MAVLink's (FRD body, NED world, yaw from north).
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius


def map_to_ned(pos_map_m: np.ndarray) -> np.ndarray:
    """``(..., 3)`` map (ENU) vectors to NED: ``[y, x, -z]``. Works for velocities too."""
    p = np.asarray(pos_map_m, dtype=float)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def ned_to_map(pos_ned_m: np.ndarray) -> np.ndarray:
    """``(..., 3)`` NED vectors to the map frame (the same swap; it is its own inverse)."""
    return map_to_ned(pos_ned_m)


def ned_to_map_xyz(north: float, east: float, down: float) -> tuple[float, float, float]:
    """One NED vector to the map frame, as plain floats (for per-message paths)."""
    return (float(east), float(north), -float(down))


def map_to_ned_xyz(x_east: float, y_north: float, z_up: float) -> tuple[float, float, float]:
    """One map vector to NED, as plain floats."""
    return (float(y_north), float(x_east), -float(z_up))


def map_to_global(
    pos_map_m: np.ndarray, home_lat_deg: float, home_lon_deg: float, home_alt_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map positions ``(..., 3)`` to latitude, longitude (degrees) and altitude AMSL (metres)."""
    p = np.asarray(pos_map_m, dtype=float)
    lat = home_lat_deg + np.degrees(p[..., 1] / EARTH_RADIUS_M)
    lon = home_lon_deg + np.degrees(p[..., 0] / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon, home_alt_m + p[..., 2]


def global_to_map(
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    alt_m: np.ndarray,
    home_lat_deg: float,
    home_lon_deg: float,
    home_alt_m: float,
) -> np.ndarray:
    """The inverse of :func:`map_to_global`: ``(..., 3)`` map positions."""
    north = np.radians(np.asarray(lat_deg, dtype=float) - home_lat_deg) * EARTH_RADIUS_M
    east = (
        np.radians(np.asarray(lon_deg, dtype=float) - home_lon_deg)
        * EARTH_RADIUS_M
        * math.cos(math.radians(home_lat_deg))
    )
    return np.stack([east, north, np.asarray(alt_m, dtype=float) - home_alt_m], axis=-1)


def yaw_map_to_ned(yaw_map_rad: np.ndarray) -> np.ndarray:
    """Heading from map east (counter-clockwise) to MAVLink yaw from north (clockwise), in
    ``(-pi, pi]``."""
    return _wrap(math.pi / 2 - np.asarray(yaw_map_rad, dtype=float))


def yaw_ned_to_map(yaw_ned_rad: np.ndarray) -> np.ndarray:
    """MAVLink yaw from north to the map's heading from east, in ``(-pi, pi]``."""
    return _wrap(math.pi / 2 - np.asarray(yaw_ned_rad, dtype=float))


def yaw_map_to_ned_float(yaw_map_rad: float) -> float:
    """:func:`yaw_map_to_ned` of one plain float (the same value, without numpy's 0-d calls)."""
    return _mirror_yaw_float(yaw_map_rad)


def yaw_ned_to_map_float(yaw_ned_rad: float) -> float:
    """:func:`yaw_ned_to_map` of one plain float (the same value, without numpy's 0-d calls)."""
    return _mirror_yaw_float(yaw_ned_rad)


def _mirror_yaw_float(yaw_rad: float) -> float:
    """pi/2 - yaw, wrapped as :func:`_wrap` does (the map-to-NED turn is its own inverse)."""
    angle = math.pi / 2 - float(yaw_rad)
    return -((-angle + math.pi) % (2 * math.pi) - math.pi)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return -((-angle + math.pi) % (2 * math.pi) - math.pi)


def rotation_map(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` body-to-map rotation of the paper's ZYX Euler angles (body z up).

    Its last column is the paper's thrust direction
    ``[s(phi) s(psi) + c(phi) c(psi) s(theta), c(phi) s(psi) s(theta) - s(phi) c(psi), c(phi) c(theta)]``.
    """
    cf, sf = np.cos(roll), np.sin(roll)
    ct, st = np.cos(pitch), np.sin(pitch)
    cp, sp = np.cos(yaw), np.sin(yaw)
    rot = np.empty((*np.shape(roll), 3, 3))
    rot[..., 0, 0] = cp * ct
    rot[..., 0, 1] = cp * st * sf - sp * cf
    rot[..., 0, 2] = sf * sp + cf * cp * st
    rot[..., 1, 0] = sp * ct
    rot[..., 1, 1] = sp * st * sf + cp * cf
    rot[..., 1, 2] = cf * sp * st - sf * cp
    rot[..., 2, 0] = -st
    rot[..., 2, 1] = ct * sf
    rot[..., 2, 2] = cf * ct
    return rot


#: Map (ENU) to NED, and body FLU (x forward, y left, z up) to FRD.
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def attitude_map_to_ned(
    roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's Euler angles (map frame, body z up) to MAVLink's roll, pitch, yaw
    (NED world, FRD body), radians, for ``ATTITUDE``."""
    r_map = rotation_map(np.asarray(roll, float), np.asarray(pitch, float), np.asarray(yaw, float))
    r_ned = _ENU_TO_NED @ r_map @ _FLU_TO_FRD
    pitch_ned = -np.arcsin(np.clip(r_ned[..., 2, 0], -1.0, 1.0))
    roll_ned = np.arctan2(r_ned[..., 2, 1], r_ned[..., 2, 2])
    yaw_ned = np.arctan2(r_ned[..., 1, 0], r_ned[..., 0, 0])
    return roll_ned, pitch_ned, yaw_ned
