"""The ``[mission]`` table of a fleet file as a :class:`MissionSpec`: what its Struct
(:class:`fleet.fleetschema.MissionTable`) cannot check (the dimension, faces against the
boundary, which gains are given, the separation's cross-field rules), checked here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covernet.errors import GainError
from covernet.gains import Gains, gains_from_poles
from covernet.separation import SeparationParams
from fleet.errors import FleetFileError
from fleet.fleetmodel import MissionSpec
from fleet.fleetschema import GainsTable, MissionTable, SeparationTable

#: Quadruple real poles of the tracking law, rad/s, when the fleet file gives none: leaders
#: slower (they travel furthest), followers faster (each layer tracks the one before it).
DEFAULT_GAINS = {"leaders": gains_from_poles([-2.5] * 4), "followers": gains_from_poles([-3.5] * 4)}

_GAIN_KEYS = ("pole", "poles", "gains")


def _given(table: GainsTable) -> list[str]:
    return [k for k in _GAIN_KEYS if getattr(table, k) is not None]


def _gains(path: Path, where: str, table: GainsTable, fallback: Gains | None) -> Gains:
    """The gains ``table`` (at ``where``) gives, else ``fallback``."""
    given = _given(table)
    if len(given) > 1:
        raise FleetFileError(
            f"{path}: {where}.{given[1]}: give only one of pole, poles and gains (also got {given[0]})"
        )
    if not given:
        if fallback is None:
            raise FleetFileError(f"{path}: {where}.pole: is required (or poles, or gains)")
        return fallback
    try:
        if table.pole is not None:
            return gains_from_poles([table.pole] * 4)
        if table.poles is not None:
            return gains_from_poles([complex(*p) if isinstance(p, list) else complex(p) for p in table.poles])
        assert table.gains is not None
        return Gains(*table.gains)
    except GainError as exc:
        raise FleetFileError(f"{path}: {where}.{given[0]}: {exc}") from None


def _fail(path: Path, key: str, message: str) -> FleetFileError:
    return FleetFileError(f"{path}: mission.{key}: {message}")


def mission_spec(path: Path, t: MissionTable) -> MissionSpec:
    """The decoded ``[mission]`` table ``t`` of the fleet file at ``path``, validated.

    Raises:
        FleetFileError: one line naming the file and the field.
    """
    dims = {len(p) for p in t.boundary}
    if len(dims) != 1:
        raise _fail(path, "boundary", "must be a list of points with 2 or 3 finite coordinates")
    boundary = np.array(t.boundary, dtype=float)
    dim = boundary.shape[1]
    if len(t.core) != dim:
        raise _fail(path, "core", f"must be a point of {dim} finite numbers (got {t.core!r})")
    if not t.epsilon < 1.0 / (dim + 1):
        raise _fail(path, "epsilon", f"must lie in [0, 1/{dim + 1}) (got {t.epsilon})")
    faces = None
    if t.faces is not None:
        if dim != 3:
            raise _fail(path, "faces", "is only for a 3-D leading polyhedron")
        if not t.faces or any(v > len(boundary) for face in t.faces for v in face):
            raise _fail(path, "faces", f"must be triangles [a, b, c] of vertex numbers 1..{len(boundary)}")
        faces = np.array(t.faces, dtype=int).reshape(-1, 3) - 1
    base = _gains(path, "mission", t, None) if _given(t) else None
    leaders = _gains(path, "mission.leaders", t.leaders, base or DEFAULT_GAINS["leaders"])
    followers = _gains(path, "mission.followers", t.followers, base or DEFAULT_GAINS["followers"])
    return MissionSpec(
        boundary=boundary,
        core=np.array(t.core, dtype=float),
        layers=t.layers,
        altitude_m=float(t.altitude_m),
        epsilon=float(t.epsilon),
        centroid=t.centroid,
        setpoint_rate_hz=float(t.setpoint_rate_hz),
        leader_gains=leaders,
        follower_gains=followers,
        regeneration_sigma_m=float(t.regeneration_sigma_m),
        regeneration_resolution=t.regeneration_resolution,
        faces=faces,
        separation=_separation(path, t.separation),
        on_gcs_loss=t.on_gcs_loss,
    )


def _separation(path: Path, t: SeparationTable) -> SeparationParams | None:
    try:
        params = SeparationParams(
            min_m=float(t.min_m),
            margin_m=float(t.margin_m),
            horizon_s=float(t.horizon_s),
            brake_m_s2=float(t.brake_m_s2),
            sense_m=float(t.sense_m),
            max_speed_m_s=float(t.max_speed_m_s),
        )
    except ValueError as exc:
        raise _fail(path, "separation", str(exc).removeprefix("separation: ")) from None
    return params if t.enabled else None
