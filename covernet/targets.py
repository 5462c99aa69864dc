"""Target sets: the points to cover and their intensities.

A target set is map-frame positions (x east, y north, z up, metres) with an intensity in
``(0, 1]`` each. The built-in shapes are the paper's three figures (elliptic, multi-circular and
triangular distributions, 500 points each) and a uniform density (coverage's textbook case,
whose plan spreads the fleet the most), drawn from a seeded generator and placed around a
centre at a scale, so that they fit any leading polygon.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covernet.errors import TargetError
from covernet.geometry import MAX_COORD_M

BUILTIN_SHAPES = ("ellipse", "circles", "triangle", "uniform")
#: The uniform shape fills the disc of this radius, times the scale (inside the inscribed circle).
UNIFORM_RADIUS = 0.95
CSV_HEADER = ("x", "y", "z", "intensity")
#: About 8 million targets: a larger target file is refused before it is read.
MAX_TARGET_FILE_BYTES = 256 * 1024 * 1024


@dataclass(frozen=True)
class Targets:
    """A target set.

    Attributes:
        positions: ``(H, 3)`` map frame, metres.
        intensity: ``(H,)`` in ``(0, 1]``.
        name: where it came from (a shape name or a file path), for reports.
    """

    positions: np.ndarray
    intensity: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        inten = np.asarray(self.intensity, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
            raise TargetError("a target set needs at least one [x, y, z] position")
        if inten.shape != (len(pos),):
            raise TargetError("a target set needs one intensity per position")
        if not (np.isfinite(pos).all() and np.isfinite(inten).all()):
            raise TargetError("target positions and intensities must be finite")
        if (inten <= 0).any() or (inten > 1).any():
            raise TargetError("target intensities must lie in (0, 1]")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "intensity", inten)

    def __len__(self) -> int:
        return len(self.positions)


def _uniform_disc(rng: np.random.Generator, count: int) -> np.ndarray:
    radius = np.sqrt(rng.random(count))
    angle = rng.random(count) * 2 * math.pi
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def _ellipse(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    unit = _uniform_disc(rng, count)
    rho2 = (unit**2).sum(1)
    xy = unit * np.array([0.72, 0.42])
    rot = math.radians(30.0)
    c, s = math.cos(rot), math.sin(rot)
    xy = xy @ np.array([[c, s], [-s, c]])
    return xy, 1.0 - 0.7 * rho2


def _circles(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    centres = np.array([[-0.45, 0.35], [0.42, 0.40], [0.10, -0.45]])
    radii = np.array([0.22, 0.18, 0.26])
    share = radii**2 / (radii**2).sum()
    sizes = np.floor(share * count).astype(int)
    sizes[np.argmax(sizes)] += count - sizes.sum()
    xy_parts, inten_parts = [], []
    for centre, radius, size in zip(centres, radii, sizes, strict=True):
        unit = _uniform_disc(rng, int(size))
        xy_parts.append(centre + radius * unit)
        inten_parts.append(0.2 + 0.8 * (1.0 - (unit**2).sum(1)))
    return np.vstack(xy_parts), np.concatenate(inten_parts)


def _triangle(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    corners = np.array([[-0.62, -0.50], [0.70, -0.32], [-0.02, 0.66]])
    u = rng.random((count, 2))
    flip = u.sum(1) > 1
    u[flip] = 1 - u[flip]
    bary = np.column_stack([1 - u.sum(1), u])
    return bary @ corners, 0.25 + 0.75 * bary[:, 2]


def _uniform(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    return UNIFORM_RADIUS * _uniform_disc(rng, count), np.ones(count)


def builtin(
    name: str,
    count: int = 500,
    seed: int = 0,
    centre_xy: tuple[float, float] = (0.0, 0.0),
    scale_m: float = 50.0,
    ground_z_m: float = 0.0,
) -> Targets:
    """One of the paper's three target distributions, or a uniform one.

    Args:
        name: ``"ellipse"``, ``"circles"``, ``"triangle"`` or ``"uniform"`` (intensity 1 on a
            disc of radius ``UNIFORM_RADIUS``).
        count: number of points (the paper: 500).
        seed: generator seed; the same seed gives the same points.
        centre_xy: where the shape is centred, map frame, metres.
        scale_m: radius of the unit disc the shape is drawn in (shape coordinates lie in
            [-0.75, 0.75], the uniform shape's within ``UNIFORM_RADIUS`` of the centre, so a scale of the
            polygon's inradius keeps them inside).
        ground_z_m: the targets' height (they lie on the ground).

    Returns:
        ``count`` targets with intensities in (0, 1].
    """
    shapes = {"ellipse": _ellipse, "circles": _circles, "triangle": _triangle, "uniform": _uniform}
    if name not in shapes:
        raise TargetError(f"unknown target shape {name!r} (one of {', '.join(BUILTIN_SHAPES)})")
    if count < 1:
        raise TargetError("a target shape needs at least one point")
    rng = np.random.default_rng(seed)
    xy, inten = shapes[name](rng, int(count))
    pos = np.column_stack([np.asarray(centre_xy) + scale_m * xy, np.full(len(xy), ground_z_m)])
    return Targets(pos, np.clip(inten, 1e-3, 1.0), name=name)


def load_csv(path: str | Path) -> Targets:
    """Read a target file: header ``x,y,z,intensity``, one target a row, metres, map frame.

    Raises:
        TargetError: naming the file and line of the first bad row (missing file, wrong header,
            wrong field count, a non-number, a non-finite value, an intensity outside (0, 1]).
    """
    path = Path(path)
    try:
        handle = path.open(newline="", encoding="utf-8")
        size = os.fstat(handle.fileno()).st_size
    except OSError as exc:
        raise TargetError(f"{path}: cannot read the target file ({exc.strerror})") from exc
    if size > MAX_TARGET_FILE_BYTES:
        handle.close()
        raise TargetError(f"{path}: a target file of {size:,} bytes (at most {MAX_TARGET_FILE_BYTES:,})")
    rows: list[list[float]] = []
    with handle:
        reader = csv.reader(handle)
        try:
            header = next(reader, None)
            if header is None:
                raise TargetError(f"{path}: the target file is empty")
            names = tuple(h.strip().lower().lstrip("\ufeff") for h in header)
            if names != CSV_HEADER:
                raise TargetError(
                    f"{path} line 1: the header must be x,y,z,intensity (got {','.join(header)})"
                )
            for row in reader:
                line = reader.line_num
                if not row or all(not f.strip() for f in row):
                    continue
                if len(row) != 4:
                    raise TargetError(
                        f"{path} line {line}: expected 4 fields x,y,z,intensity, got {len(row)}"
                    )
                try:
                    values = [float(f) for f in row]
                except ValueError:
                    raise TargetError(f"{path} line {line}: not a number in {','.join(row)!r}") from None
                if not all(math.isfinite(v) for v in values):
                    raise TargetError(f"{path} line {line}: values must be finite")
                if max(abs(v) for v in values[:3]) > MAX_COORD_M:
                    raise TargetError(f"{path} line {line}: a coordinate beyond {MAX_COORD_M:g} m")
                if not 0.0 < values[3] <= 1.0:
                    raise TargetError(f"{path} line {line}: intensity {row[3].strip()} is outside (0, 1]")
                rows.append(values)
        except csv.Error as exc:
            raise TargetError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError:
            raise TargetError(f"{path}: not a UTF-8 text file") from None
    if not rows:
        raise TargetError(f"{path}: the target file has no targets")
    data = np.array(rows)
    return Targets(data[:, :3], data[:, 3], name=str(path))


def write_csv(targets: Targets, path: str | Path) -> None:
    """Write a target file that :func:`load_csv` reads back exactly (repr precision)."""
    with Path(path).open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_HEADER)
        for (x, y, z), t in zip(targets.positions, targets.intensity, strict=True):
            writer.writerow([repr(float(x)), repr(float(y)), repr(float(z)), repr(float(t))])
