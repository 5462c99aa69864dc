"""Shared fixtures: the paper's two networks and a target set (built once per session)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covernet.network import Network, build_network
from covernet.targets import Targets, builtin

SQUARE = np.array([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]])


def regular_polygon(sides: int, radius: float = 50.0, phase: float = math.pi / 2) -> np.ndarray:
    """``(sides, 2)`` counter-clockwise vertices of a regular polygon centred on the origin."""
    ang = phase + 2 * math.pi * np.arange(sides) / sides
    return radius * np.column_stack([np.cos(ang), np.sin(ang)])


@pytest.fixture(scope="session")
def square57() -> Network:
    """The paper's 57-agent fleet: a 100 m square, core at the centre, 3 layers, at 10 m."""
    return build_network(SQUARE, np.zeros(2), 3, altitude_m=10.0)


@pytest.fixture(scope="session")
def pentagon26() -> Network:
    """The paper's Fig. 1 example: a pentagon with 2 layers."""
    return build_network(regular_polygon(5), np.zeros(2), 2)


@pytest.fixture(scope="session")
def ellipse_targets() -> Targets:
    return builtin("ellipse", seed=1)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A whole live fleet's flight (``support.LIVE_FLIGHT``) is slow: ``-m "not slow"`` leaves it
    to the full suite."""
    for item in items:
        if item.get_closest_marker("flaky") is not None:
            item.add_marker(pytest.mark.slow)
