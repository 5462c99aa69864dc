"""Gaussian-smoothing regeneration: the stand-in targets of a zone that holds none."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet import geometry
from covernet.regeneration import Regenerator, lattice


def random_zone(rng: np.random.Generator, dim: int, scale: float, centre: np.ndarray) -> np.ndarray:
    while True:
        v = centre + rng.normal(size=(dim + 1, dim)) * scale
        # well-shaped enough that barycentric coordinates are accurate
        if geometry.simplex_volume(v) > 1e-4 * scale**dim:
            return v


@pytest.mark.parametrize("dim,k", [(2, 1), (2, 6), (3, 4), (2, 0)])
def test_lattice(dim: int, k: int) -> None:
    lam = lattice(dim, k)
    assert lam.shape == (math.comb(k + dim, dim), dim + 1)
    assert (lam > 0).all()
    np.testing.assert_allclose(lam.sum(1), 1.0)
    assert len(np.unique(lam.round(12), axis=0)) == len(lam)
    assert not lam.flags.writeable


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    log_scale=st.floats(-1, 3),
    log_far=st.floats(-2, 4),
    sigma=st.floats(0.1, 20.0),
    resolution=st.integers(1, 8),
    n_targets=st.integers(1, 300),
)
def test_regenerated_centroid_strictly_inside(
    seed: int, dim: int, log_scale: float, log_far: float, sigma: float, resolution: int, n_targets: int
) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n_targets, dim)) * 20
    inten = rng.uniform(1e-3, 1.0, n_targets)
    reg = Regenerator(pts, inten, sigma_m=sigma, resolution=resolution)
    scale = 10.0**log_scale
    far = 10.0**log_far  # zones near the targets and zones 10 km away
    zones = np.array(
        [random_zone(rng, dim, scale, rng.normal(size=dim) * far) for _ in range(int(rng.integers(1, 12)))]
    )
    cen = reg.centroids(zones)
    assert cen.shape == (len(zones), dim)
    assert np.isfinite(cen).all()
    for z, c in zip(zones, cen, strict=True):
        lam = geometry.barycentric_in(c, z)[0]
        assert (lam > 0).all(), lam
    # one by one, through samples(), gives the same centroids
    for z, c in zip(zones[:3], cen[:3], strict=True):
        points, weights = reg.samples(z)
        assert (weights >= 0).all() and (weights <= 1).all() and weights.max() == pytest.approx(1.0)
        assert (geometry.barycentric_in(points, z) > 0).all()
        np.testing.assert_allclose(weights @ points / weights.sum(), c, rtol=1e-9, atol=1e-9 * scale)


def test_sample_intensities_are_positive() -> None:
    reg = Regenerator(np.zeros((1, 2)), np.ones(1), sigma_m=0.25)
    zone = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    _, inten = reg.samples(zone)
    assert inten.max() == 1.0
    assert (inten > 0).all()


def test_regeneration_leans_towards_the_mass() -> None:
    # one target to the east of a zone: the regenerated centroid moves east of the vertex mean
    zone = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 10.0]])
    for target, sign in (([20.0, 3.0], 1.0), ([-10.0, 3.0], -1.0)):
        reg = Regenerator(np.array([target]), np.array([1.0]), sigma_m=5.0)
        c = reg.centroids(zone[None])[0]
        assert sign * (c[0] - zone[:, 0].mean()) > 0.5


def test_uniform_smoothing_gives_the_lattice_centroid() -> None:
    # targets everywhere at equal intensity and a wide Gaussian: the density over the zone is
    # nearly flat, and the centroid is the lattice's centroid, the zone's vertex mean
    g = np.linspace(-100, 100, 81)
    pts = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    reg = Regenerator(pts, np.ones(len(pts)), sigma_m=30.0, neighbours=len(pts))
    zone = np.array([[-10.0, -10.0], [10.0, -10.0], [0.0, 10.0]])
    np.testing.assert_allclose(reg.centroids(zone[None])[0], zone.mean(0), atol=0.05)


def test_far_zone_is_defined() -> None:
    reg = Regenerator(np.zeros((1, 2)), np.ones(1), sigma_m=0.5)
    zone = np.array([[1e4, 1e4], [1e4 + 10, 1e4], [1e4, 1e4 + 10]])
    c = reg.centroids(zone[None])[0]
    lam = geometry.barycentric_in(c, zone)[0]
    assert (lam > 0).all()
    # all the weight sits on the lattice point nearest the target, next to vertex 0
    assert lam[0] == lam.max()


def test_empty_batch_and_bad_sigma() -> None:
    reg = Regenerator(np.zeros((3, 2)), np.ones(3))
    assert reg.centroids(np.zeros((0, 3, 2))).shape == (0, 2)
    with pytest.raises(ValueError, match="sigma"):
        Regenerator(np.zeros((3, 2)), np.ones(3), sigma_m=0.0)
