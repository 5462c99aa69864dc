"""The ``[mission]`` table of a fleet file: the leading polytope, the law's parameters, the
gains of leaders and followers (``pole`` | ``poles`` | ``gains``, with ``[mission.leaders]`` /
``[mission.followers]`` overrides) and ``[mission.separation]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from covernet import geometry
from covernet.errors import GainError
from covernet.gains import Gains, gains_from_poles
from covernet.separation import SeparationParams
from fleet.codecs import GCS_LOSS_POLICIES, SETPOINT_RATE_HZ_RANGE
from fleet.fleetmodel import MissionSpec
from fleet.tomltable import Table

#: Quadruple real poles of the tracking law, rad/s, when the fleet file gives none: leaders
#: slower (they travel furthest), followers faster (each layer tracks the one before it).
DEFAULT_GAINS = {"leaders": gains_from_poles([-2.5] * 4), "followers": gains_from_poles([-3.5] * 4)}


def _gains(table: Table, fallback: Gains | None) -> Gains:
    given = [k for k in ("pole", "poles", "gains") if table.has(k)]
    if len(given) > 1:
        table.fail(given[1], f"give only one of pole, poles and gains (also got {given[0]})")
    try:
        if not given:
            if fallback is None:
                table.fail("pole", "is required (or poles, or gains)")
            return fallback  # type: ignore[return-value]
        key = given[0]
        if key == "pole":
            pole = table.get("pole", kind="float")
            return gains_from_poles([pole] * 4)
        if key == "poles":
            raw = table.get("poles", kind="list")
            poles: list[complex] = []
            for p in raw:
                if isinstance(p, (int, float)) and not isinstance(p, bool):
                    poles.append(complex(p))
                elif isinstance(p, list) and len(p) == 2 and all(isinstance(c, (int, float)) for c in p):
                    poles.append(complex(p[0], p[1]))
                else:
                    table.fail("poles", "each pole is a number or [real, imaginary]")
            return gains_from_poles(poles)
        raw = table.get("gains", kind="list")
        if len(raw) != 4 or not all(isinstance(k, (int, float)) and not isinstance(k, bool) for k in raw):
            table.fail("gains", "must be four numbers [k1, k2, k3, k4]")
        return Gains(*(float(k) for k in raw))
    except GainError as exc:
        table.fail(given[0], str(exc))
    raise AssertionError("unreachable")


def mission_table(path: Path, data: Any) -> MissionSpec:
    """The ``[mission]`` table ``data`` of the fleet file at ``path``, validated.

    Raises:
        FleetFileError: one line naming the file and the field.
    """
    t = Table(path, "mission", data)
    boundary = t.points("boundary", (2, 3))
    dim = boundary.shape[1]
    core = t.point("core", dim)
    layers = t.get("layers", kind="int")
    if layers < 1:
        t.fail("layers", f"must be >= 1 (got {layers})")
    if layers > 10:
        t.fail("layers", f"must be <= 10 ({layers} layers would be over 10^5 agents per sector)")
    altitude = t.positive("altitude_m", 10.0)
    epsilon = t.get("epsilon", 1e-3, "float")
    if not 0 <= epsilon < 1.0 / (dim + 1):
        t.fail("epsilon", f"must lie in [0, 1/{dim + 1}) (got {epsilon})")
    centroid = t.get("centroid", "weighted", "str")
    if centroid not in ("weighted", "count"):
        t.fail("centroid", f"must be 'weighted' or 'count' (got {centroid!r})")
    rate = t.positive("setpoint_rate_hz", 20.0)
    low_hz, high_hz = SETPOINT_RATE_HZ_RANGE
    if not low_hz <= rate <= high_hz:
        t.fail("setpoint_rate_hz", f"must lie in {low_hz:g}..{high_hz:g} Hz (got {rate:g})")
    sigma = t.positive("regeneration_sigma_m", 2.0)
    if not 1e-3 <= sigma <= geometry.MAX_COORD_M:
        t.fail("regeneration_sigma_m", f"must lie in 0.001..{geometry.MAX_COORD_M:g} m (got {sigma:g})")
    resolution = t.get("regeneration_resolution", 6, "int")
    if not 1 <= resolution <= 40:
        t.fail("regeneration_resolution", f"must lie in 1..40 (got {resolution})")
    faces = None
    if t.has("faces"):
        if dim != 3:
            t.fail("faces", "is only for a 3-D leading polyhedron")
        raw = t.get("faces", kind="list")
        try:
            faces = np.array(raw, dtype=int) - 1
        except (TypeError, ValueError):
            t.fail("faces", "must be a list of [a, b, c] vertex numbers (1-based)")
        if faces.ndim != 2 or faces.shape[1] != 3 or (faces < 0).any() or (faces >= len(boundary)).any():
            t.fail("faces", f"must be triangles [a, b, c] of vertex numbers 1..{len(boundary)}")
    base = _gains(t, None) if any(t.has(k) for k in ("pole", "poles", "gains")) else None
    subtables = {}
    for role in ("leaders", "followers"):
        sub = Table(path, f"mission.{role}", t.get(role, {}, "table"))
        subtables[role] = _gains(sub, base or DEFAULT_GAINS[role])
        sub.finish()
    separation = _separation(Table(path, "mission.separation", t.get("separation", {}, "table")))
    on_gcs_loss = t.get("on_gcs_loss", "continue", "str")
    if on_gcs_loss not in GCS_LOSS_POLICIES:
        t.fail("on_gcs_loss", f"must be 'continue' or 'hold' (got {on_gcs_loss!r})")
    t.finish()
    return MissionSpec(
        boundary=boundary,
        core=core,
        layers=int(layers),
        altitude_m=altitude,
        epsilon=float(epsilon),
        centroid=centroid,
        setpoint_rate_hz=rate,
        leader_gains=subtables["leaders"],
        follower_gains=subtables["followers"],
        regeneration_sigma_m=sigma,
        regeneration_resolution=int(resolution),
        faces=faces,
        separation=separation,
        on_gcs_loss=on_gcs_loss,
    )


def _separation(t: Table) -> SeparationParams | None:
    enabled = t.get("enabled", True)
    if not isinstance(enabled, bool):
        t.fail("enabled", f"must be true or false (got {enabled!r})")
    d = SeparationParams()
    values = {
        "min_m": t.positive("min_m", d.min_m),
        "margin_m": t.get("margin_m", d.margin_m, "float"),
        "horizon_s": t.get("horizon_s", d.horizon_s, "float"),
        "brake_m_s2": t.positive("brake_m_s2", d.brake_m_s2),
        "sense_m": t.positive("sense_m", d.sense_m),
        "max_speed_m_s": t.get("max_speed_m_s", d.max_speed_m_s, "float"),
    }
    t.finish()
    try:
        params = SeparationParams(**{k: float(v) for k, v in values.items()})
    except ValueError as exc:
        t.fail(None, str(exc).removeprefix("separation: "))
    return params if enabled else None
