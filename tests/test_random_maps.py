"""The whole method on maps nobody planned for: a fast dry run (the default mission's square at
two layers, 21 agents, ArduCopter-shaped vehicles) on two dozen seeded random maps of every
family, each keeping the separation and settling at the plan that gcs plan writes."""

from __future__ import annotations

import numpy as np
import pytest
from support import REPO

from covernet import metrics, placement
from covernet.mapgen import map_suite
from fleet.fleetfile import load
from gcs.mission import fly, plan_for

MAPS = 24
FIRST_SEED = 500
DURATION_S = 40.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    text = (REPO / "deploy" / "fleet.toml").read_text().replace("layers = 3 ", "layers = 2 ", 1)
    path = tmp_path_factory.mktemp("maps") / "fleet.toml"
    path.write_text(text)
    loaded = load(path)
    assert loaded.network.n_agents == 21
    return loaded


#: Maps also flown by ``pytest -m "not slow"`` (the rest only in the full suite).
QUICK_MAPS = (0, 4, 5)


@pytest.mark.parametrize(
    "index", [i if i in QUICK_MAPS else pytest.param(i, marks=pytest.mark.slow) for i in range(MAPS)]
)
def test_a_random_map_keeps_the_separation_and_settles(fleet, index: int) -> None:
    m = fleet.mission
    targets = map_suite(MAPS, m.boundary[:, :2], m.core[:2], first_seed=FIRST_SEED)[index]
    p = plan_for(fleet, targets)
    assert (p.placement != placement.PLACED_BLOCKED).all(), targets.name
    clear_m = m.separation.min_m + m.separation.margin_m
    d = np.hypot(*(p.desired_positions[:, None, :2] - p.desired_positions[None, :, :2]).T)
    assert d[np.triu_indices(len(d), 1)].min() >= clear_m - 1e-9, targets.name
    flight = fly(fleet, targets, DURATION_S)
    closest = metrics.min_separation(flight.t_s, flight.positions, horizontal=True)
    assert closest.distance_m >= m.separation.min_m, f"{targets.name}: {closest}"
    err = metrics.max_error(flight.positions, p.desired_positions)
    settled = metrics.settle_time(flight.t_s, err, 0.1)
    assert settled is not None, f"{targets.name}: {err[-1]:.2f} m from the plan after {DURATION_S} s"
