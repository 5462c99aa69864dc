"""Flight metrics: settling, separation, locational cost, the Lloyd baseline, weight error."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from covernet.metrics import (
    lloyd,
    locational_cost,
    max_error,
    min_separation,
    settle_time,
    unsettled,
    weight_error,
)

T = np.arange(6, dtype=float) * 0.5  # 0, 0.5, ..., 2.5


@pytest.mark.parametrize(
    "value,expected",
    [
        ([5.0, 0.5, 2.0, 0.5, 0.1, 0.05], 1.5),  # dips below at 0.5 but comes back up
        ([0.1, 0.1, 0.1, 0.1, 0.1, 0.1], 0.0),  # below from the start
        ([5.0, 4.0, 3.0, 2.0, 1.5, 0.9], 2.5),  # only the last sample
        ([5.0, 0.1, 0.1, 0.1, 0.1, 2.0], None),  # last sample above
        ([5.0, 0.1, 0.1, 0.1, 0.1, 1.0], None),  # equal is not below
        ([0.1, 1.0, 0.1, 0.1, 0.1, 0.1], 1.0),  # touching the threshold resets
        ([0.1, np.nan, 0.1, 0.1, 0.1, 0.1], 1.0),  # NaN is not below
        ([0.1, 0.1, 0.1, 0.1, 0.1, np.nan], None),
    ],
)
def test_settle_time(value: list, expected: float | None) -> None:
    got = settle_time(T, np.array(value), 1.0)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected)


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.floats(0, 2, allow_nan=False), min_size=1, max_size=40), thr=st.floats(0.1, 1.9))
def test_settle_time_definition(values: list, thr: float) -> None:
    v = np.array(values)
    t = np.arange(len(v)) * 0.1
    got = settle_time(t, v, thr)
    if v[-1] >= thr:
        assert got is None
        return
    assert got is not None
    k = int(np.argmin(np.abs(t - got)))
    assert (v[k:] < thr).all()
    assert k == 0 or v[k - 1] >= thr


def test_max_error() -> None:
    desired = np.zeros((3, 3))
    pos = np.zeros((2, 3, 3))
    pos[0, 1] = [3.0, 4.0, 0.0]
    pos[1, 2] = [0.0, 0.0, -1.0]
    np.testing.assert_allclose(max_error(pos, desired), [5.0, 1.0])


def test_min_separation_finds_pair_and_time() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    pos = np.zeros((4, 4, 3))
    pos[:, 0] = [0.0, 0.0, 10.0]
    pos[:, 1] = [20.0, 0.0, 10.0]
    pos[:, 2] = [0.0, 20.0, 10.0]
    pos[:, 3] = [[20, 20, 10], [20, 3, 10], [20, 0.7, 10], [20, 5, 10]]  # agent 4 passes agent 2
    sep = min_separation(t, pos)
    assert sep.distance_m == pytest.approx(0.7)
    assert sep.t_s == pytest.approx(0.2)
    assert (sep.agent_a, sep.agent_b) == (2, 4)


def test_min_separation_horizontal() -> None:
    t = np.array([0.0, 1.0])
    pos = np.array(
        [
            [[0.0, 0, 10], [0.2, 0, 15], [5.0, 0, 10]],  # 1 and 2 nearly stacked, 5 m apart in z
            [[0.0, 0, 10], [0.0, 0.5, 14], [9.0, 0, 10]],  # 1 and 2: 0.5 m horizontally, ~4 m in 3-D
        ]
    )
    three_d = min_separation(t, pos)
    assert three_d.distance_m == pytest.approx(np.hypot(0.5, 4.0))
    assert (three_d.t_s, three_d.agent_a, three_d.agent_b) == (1.0, 1, 2)
    flat = min_separation(t, pos, horizontal=True, band_m=np.inf)
    assert flat.distance_m == pytest.approx(0.2)
    assert (flat.t_s, flat.agent_a, flat.agent_b) == (0.0, 1, 2)
    # by default only agents at one level (within 2 m of each other's altitude) count
    level = min_separation(t, pos, horizontal=True)
    assert level.distance_m == pytest.approx(5.0)
    assert (level.t_s, level.agent_a, level.agent_b) == (0.0, 1, 3)


@pytest.mark.parametrize("horizontal", [False, True])
def test_min_separation_of_coincident_agents(horizontal: bool) -> None:
    # agents 1 and 3 at one point (in 3-D, or stacked when measured horizontally)
    pos = np.array([[[5.0, 5.0, 10.0], [1.0, 1.0, 1.0], [5.0, 5.0, 10.0 + 5.0 * horizontal]]])
    sep = min_separation(np.array([0.0]), pos, horizontal=horizontal, band_m=np.inf)
    assert sep.distance_m == 0.0
    assert (sep.agent_a, sep.agent_b) == (1, 3)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), steps=st.integers(1, 6))
def test_min_separation_brute_force(seed: int, n: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-20, 20, (steps, n, 3))
    t = np.arange(steps) * 0.05
    sep = min_separation(t, pos)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    d[:, np.arange(n), np.arange(n)] = np.inf
    assert sep.distance_m == pytest.approx(d.min())
    k = int(np.rint(sep.t_s / 0.05))
    assert d[k, sep.agent_a - 1, sep.agent_b - 1] == pytest.approx(d.min())
    assert 1 <= sep.agent_a < sep.agent_b <= n


def test_locational_cost_hand_example() -> None:
    agents = np.array([[0.0, 0.0], [10.0, 0.0]])
    points = np.array([[1.0, 0.0], [9.0, 0.0], [5.0, 1.0]])
    inten = np.array([1.0, 0.5, 1.0])
    # squared distances to the nearest agent: 1, 1, 26
    assert locational_cost(agents, points, inten) == pytest.approx((1.0 + 0.5 + 26.0) / 3.0)
    assert locational_cost(points, points, inten) == 0.0


def test_lloyd_two_clusters() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(200, 2)) * 0.5 + [-10.0, 0.0]
    b = rng.normal(size=(300, 2)) * 0.5 + [10.0, 3.0]
    pts = np.vstack([a, b])
    inten = rng.uniform(0.2, 1.0, len(pts))
    start = np.array([[-1.0, 5.0], [1.0, -5.0]])
    agents, cost, iterations = lloyd(pts, inten, start)
    assert iterations < 300  # converged before the limit
    order = np.argsort(agents[:, 0])
    wa, wb = inten[:200], inten[200:]
    np.testing.assert_allclose(agents[order[0]], wa @ a / wa.sum(), atol=1e-9)
    np.testing.assert_allclose(agents[order[1]], wb @ b / wb.sum(), atol=1e-9)
    assert cost == pytest.approx(locational_cost(agents, pts, inten))
    assert cost < locational_cost(start, pts, inten)
    np.testing.assert_array_equal(start, [[-1.0, 5.0], [1.0, -5.0]])  # the start is not modified


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_agents=st.integers(1, 10), iterations=st.integers(1, 30))
def test_lloyd_never_increases_the_cost(seed: int, n_agents: int, iterations: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-30, 30, (300, 2))
    inten = rng.uniform(0.01, 1.0, 300)
    start = rng.uniform(-60, 60, (n_agents, 2))
    before = locational_cost(start, pts, inten)
    costs = [before]
    agents = start
    for _ in range(3):
        agents, cost, _ = lloyd(pts, inten, agents, iterations=iterations)
        costs.append(cost)
    assert all(b <= a + 1e-9 * max(1.0, a) for a, b in itertools.pairwise(costs))
    # an agent that owns no target stays where it started
    _, owner = cKDTree(start).query(pts)
    idle = np.setdiff1d(np.arange(n_agents), owner)
    one, _, _ = lloyd(pts, inten, start, iterations=1)
    np.testing.assert_array_equal(one[idle], start[idle])


def test_weight_error() -> None:
    desired = np.array([[0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3]])
    w = np.array(
        [
            [[0.2, 0.3, 0.5], [0.5, 0.25, 0.25]],
            [[0.25, 0.3, 0.45], [1 / 3, 1 / 3, 1 / 3]],
        ]
    )
    err = weight_error(w, desired)
    assert err.shape == (2, 2)
    np.testing.assert_allclose(err, [[0.0, 0.5 - 1 / 3], [0.05, 0.0]], atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 8), steps=st.integers(1, 6))
def test_min_separation_at_one_level_brute_force(seed: int, n: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-5, 5, (steps, n, 3))
    t = np.arange(steps) * 0.05
    sep = min_separation(t, pos, horizontal=True, band_m=2.0)
    d = np.linalg.norm(pos[:, :, None, :2] - pos[:, None, :, :2], axis=-1)
    dz = np.abs(pos[:, :, None, 2] - pos[:, None, :, 2])
    d[dz > 2.0] = np.inf
    d[:, np.arange(n), np.arange(n)] = np.inf
    assert sep.distance_m == pytest.approx(d.min())


@given(
    st.lists(
        st.tuples(st.floats(0.0, 50.0), st.floats(-2.0, 2.0), st.floats(0.0, 6.283), st.floats(0.0, 1.0)),
        min_size=1,
        max_size=8,
    )
)
@settings(max_examples=60, deadline=None)
def test_unsettled_names_every_agent_off_its_plan_and_which_stopped_closing(agents: list) -> None:
    """Each agent ends ``final`` metres off its plan after closing at ``rate`` m/s over the last
    5 s (in a direction ``angle``), and jitters by ``jitter`` m on the way: exactly those over
    0.1 m are named, farthest first, stalled exactly when they closed slower than 0.05 m/s,
    whatever the jitter (a vehicle circling in place is not on its way)."""
    # an agent ending at the threshold itself is on one side or the other by a rounding of cos/sin
    assume(all(abs(a[0] - 0.1) > 1e-9 for a in agents))
    t = np.arange(0.0, 20.01, 0.05)
    desired = np.zeros((len(agents), 3))
    pos = np.zeros((len(t), len(agents), 3))
    for k, (final, rate, angle, jitter) in enumerate(agents):
        dist = np.clip(final + rate * (t[-1] - t), 0.0, None)
        wobble = jitter * np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0)
        wobble[-1] = 0.0
        wobble[np.searchsorted(t, t[-1] - 5.0)] = 0.0
        pos[:, k, 0] = dist * np.cos(angle) + wobble
        pos[:, k, 1] = dist * np.sin(angle)
    got = unsettled(t, pos, desired)
    assert sorted(u.agent for u in got) == [k + 1 for k, a in enumerate(agents) if a[0] > 0.1]
    finals = [agents[u.agent - 1][0] for u in got]
    assert all(a >= b - 1e-9 for a, b in itertools.pairwise(finals))  # farthest first
    start = int(np.searchsorted(t, t[-1] - 5.0))
    span_s = t[-1] - t[start]
    for u in got:
        final, rate = agents[u.agent - 1][:2]
        closing = (max(final + rate * span_s, 0.0) - final) / span_s
        assert u.error_m == pytest.approx(final, abs=1e-9)
        assert u.closing_m_s == pytest.approx(closing, abs=1e-9)
        assert u.stalled == (closing < 0.05)
