"""The random target maps (covernet/mapgen.py) that the property tests and the bench fly."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SQUARE, regular_polygon

from covernet import geometry
from covernet.mapgen import FAMILIES, map_suite, random_map


@pytest.mark.parametrize("family", FAMILIES)
def test_a_map_is_seeded_inside_its_polygon_and_valid(family: str) -> None:
    for boundary in (SQUARE, regular_polygon(6, 40.0)):
        core = boundary.mean(axis=0) * 0.0
        a = random_map(family, 3, boundary, core)
        b = random_map(family, 3, boundary, core)
        np.testing.assert_array_equal(a.positions, b.positions)
        assert a.name == f"{family}-3"
        assert len(a) >= 3 and (a.intensity > 0).all() and (a.intensity <= 1).all()
        assert (a.positions[:, 2] == 0.0).all()
        inside = np.zeros(len(a), bool)
        for k in range(len(boundary)):
            tri = np.array([core, boundary[k], boundary[(k + 1) % len(boundary)]])
            inside |= geometry.inside(geometry.barycentric_in(a.positions[:, :2], tri), 1e-7)
        assert inside.all()
        other = random_map(family, 4, boundary, core)
        assert len(other) != len(a) or not np.array_equal(other.positions, a.positions)


def test_the_edges_family_puts_targets_on_the_zones_shared_faces() -> None:
    t = random_map("edges", 0, SQUARE, np.zeros(2))
    xy = t.positions[:, :2]
    on_spoke = np.isclose(np.abs(xy[:, 0]), np.abs(xy[:, 1]), atol=1e-9)  # the square's spokes: |x| = |y|
    assert on_spoke.sum() >= 10
    assert (np.hypot(*xy.T) < 1e-12).any()  # and on the core


def test_a_suite_cycles_through_the_families() -> None:
    maps = map_suite(13, SQUARE, np.zeros(2), first_seed=5)
    assert [m.name for m in maps[:7]] == [f"{f}-5" for f in FAMILIES] + ["mixture-6"]
    assert len({m.name for m in maps}) == 13
    with pytest.raises(ValueError, match="family"):
        random_map("spiral", 0, SQUARE, np.zeros(2))
