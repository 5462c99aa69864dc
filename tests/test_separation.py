"""Separation (covernet/separation.py): the setpoint correction and the dry runs it keeps apart."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from support import REPO

from covernet import metrics
from covernet.fleetseparation import separate_fleet
from covernet.separation import (
    DETOUR_SLACK_M,
    NEAR_M,
    SeparationParams,
    detour_offset,
    own_reach_m,
    range_speed_m_s,
    report_radius_m,
    reported_pairs,
    separate_one,
    stop_room_m,
)
from covernet.simulate import simulate
from covernet.targets import Targets
from fleet.fleetfile import builtin_for, load
from gcs.mission import fly, plan_for

P = SeparationParams()
#: The distance the cell keeps at rest: min_m and a quarter of the margin (1.1 m).
REST = P.rest_m


def test_the_distances_kept() -> None:
    assert REST == pytest.approx(1.1)
    assert P.min_m + P.margin_m == pytest.approx(1.4)  # what the plan keeps (covernet.placement)


def test_nobody_near_leaves_the_law_s_setpoint() -> None:
    sp = np.array([15.0, -4.0, 10.0])
    out = separate_one(sp, np.zeros(3), np.zeros(3), np.array([[P.sense_m + 1, 0, 10.0]]), P)
    assert np.array_equal(out, sp)
    assert np.array_equal(separate_one(sp, np.zeros(3), np.zeros(3), np.zeros((0, 3)), P), sp)


def test_a_setpoint_may_take_half_the_gap_beyond_the_distance_to_keep() -> None:
    pos = np.array([0.0, 0.0, 10.0])
    other = np.array([[REST + 4.0, 0.0, 10.0]])  # 4 m beyond the distance kept, due east
    out = separate_one(np.array([20.0, 0.0, 10.0]), pos, np.zeros(3), other, P)
    assert out == pytest.approx([2.0, 0.0, 10.0])  # its half: the other vehicle takes the rest
    short = np.array([1.5, 0.0, 10.0])  # asks for less than its half: untouched
    assert np.array_equal(separate_one(short, pos, np.zeros(3), other, P), short)


def test_a_setpoint_through_a_close_vehicle_is_turned_away_keeping_its_sideways_part() -> None:
    pos = np.array([0.0, 0.0, 10.0])
    other = np.array([[1.0, 0.0, 10.0]])  # just east, inside the distance kept
    sp = np.array([20.0, 5.0, 10.0])  # the law wants to go east, through it
    out = separate_one(sp, pos, np.zeros(3), other, P)
    assert out[0] == pytest.approx((1.0 - REST) / 2)  # a little west: away from it
    assert out[1] == pytest.approx(5.0)  # the sideways part is kept: they slide past
    assert out[2] == 10.0


def test_approaching_fast_leaves_room_to_react_and_brake() -> None:
    pos, sp = np.array([0.0, 0.0, 10.0]), np.array([20.0, 0.0, 10.0])
    other = np.array([[3.0, 0.0, 10.0]])
    half = (3.0 - REST) / 2
    slow = separate_one(sp, pos, np.array([0.2, 0, 0]), other, P)
    fast = separate_one(sp, pos, np.array([4.0, 0, 0]), other, P)
    away_from = separate_one(sp, pos, np.array([-4.0, 0, 0]), other, P)
    # closing at 0.2 m/s: its reaction and braking room, and as much again for the other
    # vehicle (its velocity unknown here: taken to close as fast)
    room = P.horizon_s * 0.2 + 0.2 * 0.2 / P.brake_m_s2
    assert slow[0] == pytest.approx(half - room)
    assert away_from[0] == pytest.approx(half)  # speed away from it costs nothing, and earns nothing
    assert fast[0] == pytest.approx(0.0)  # 3 m apart closing at 4 m/s: brake here, hard
    assert separate_one(sp, pos, np.array([9.0, 0, 0]), other, P)[0] == pytest.approx(0.0)  # not back
    # the other's own speed towards it is counted when the sensor reports it
    coming = separate_one(sp, pos, np.zeros(3), other, P, False, np.array([[-1.0, 0, 0]]))
    assert coming[0] == pytest.approx(half - stop_room_m(P, 1.0) / 2)
    going = separate_one(sp, pos, np.zeros(3), other, P, False, np.array([[1.0, 0, 0]]))
    assert going[0] == pytest.approx(half)


def test_turning_costs_braking_room_sideways_too() -> None:
    """A vehicle flying sideways at 4 m/s with 0.5 m/s towards another cannot take that part
    out at the full braking rate while its velocity turns: it keeps more room than 0.5 m/s
    alone would need."""
    plain = stop_room_m(P, 0.5)
    turning = own_reach_m(P, np.array([0.5]), 4.0)[0]
    assert turning == pytest.approx(P.horizon_s * 0.5 + 0.5 * 4.0 / P.brake_m_s2)
    assert turning > 3 * plain
    assert own_reach_m(P, np.array([-2.0]), 4.0)[0] == 0.0


def test_a_pair_already_too_close_is_pushed_apart_by_half_the_shortfall_each() -> None:
    pos, sp = np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, 10.0])
    out = separate_one(sp, pos, np.array([3.0, 0, 0]), np.array([[0.6, 0.0, 10.0]]), P)
    assert out[0] == pytest.approx(-(REST - 0.6) / 2)


def test_a_crowd_bounds_the_setpoint_by_every_face() -> None:
    pos = np.array([0.0, 0.0, 10.0])
    others = np.array([[3.1, 0.0, 10.0], [0.0, 3.1, 10.0], [-3.1, 0.0, 10.0], [0.0, -3.1, 10.0]])
    for sp in (np.array([10.0, 10.0, 10.0]), np.array([-20.0, 4.0, 10.0]), np.array([0.3, -20, 10])):
        out = separate_one(sp, pos, np.zeros(3), others, P)
        assert np.abs(out[:2]).max() <= 1.0 + 1e-9  # inside the buffered cell, a 2 m square
    assert separate_one(np.array([10.0, 10.0, 10.0]), pos, np.zeros(3), others, P)[:2] == pytest.approx(
        [1.0, 1.0]
    )


def _walk(goal_m, wall_m, steps: int = 200) -> tuple[np.ndarray, float]:
    """A vehicle that reaches each corrected setpoint by the next decision, from the origin
    towards ``goal_m`` past vehicles that stay put: where it ends and its closest approach."""
    pos, closest = np.array([0.0, 0.0, 10.0]), np.inf
    for _ in range(steps):
        pos = separate_one(goal_m, pos, np.zeros(3), wall_m, P)
        closest = min(closest, float(np.hypot(*(wall_m[:, :2] - pos[:2]).T).min()))
    return pos, closest


def test_a_blocked_agent_walks_round_a_wall_it_cannot_pass_through(monkeypatch) -> None:
    """Three vehicles 1.6 m apart across the way leave no gap to pass (2.4 m would): sliding
    along the faces stops where the middle one's face is square to the goal, the right-hand
    rule walks along them and round the end, and the goal is reached, never closer than
    the distance kept to any."""
    import covernet.separation as separation

    goal = np.array([10.0, 0.0, 10.0])
    wall = np.array([[3.0, 1.6, 10.0], [3.0, 0.0, 10.0], [3.0, -1.6, 10.0]])
    pos, closest = _walk(goal, wall)
    assert np.hypot(*(pos - goal)[:2]) < 0.01
    assert closest >= REST - 1e-9
    assert pos[2] == 10.0
    monkeypatch.setattr(separation, "BLOCKED_PROGRESS", -np.inf)  # the rule off: stuck
    stuck, _ = _walk(goal, wall)
    assert np.hypot(*(stuck - goal)[:2]) > 5.0


def _head_on(steps: int = 300) -> tuple[np.ndarray, np.ndarray, float]:
    a, b = np.array([0.0, 0.0, 10.0]), np.array([10.0, 0.0, 10.0])
    goal_a, goal_b = b.copy(), a.copy()
    closest = np.inf
    for _ in range(steps):
        a, b = (
            separate_one(goal_a, a, np.zeros(3), b[None], P),
            separate_one(goal_b, b, np.zeros(3), a[None], P),
        )
        closest = min(closest, float(np.hypot(*(a - b)[:2])))
    return a - goal_a, b - goal_b, closest


def test_two_agents_meeting_head_on_get_past_each_other_keeping_their_distance() -> None:
    """Each aims at the other's start: they swap places, never closer than the distance kept."""
    miss_a, miss_b, closest = _head_on()
    assert np.hypot(*miss_a[:2]) < 0.01 and np.hypot(*miss_b[:2]) < 0.01
    assert closest >= REST - 1e-9


def _walk_among_standing(goal_m, standing_m, steps: int = 300) -> tuple[np.ndarray, float]:
    """As :func:`_walk`, with the others reported standing (velocity zero)."""
    pos, closest = np.array([0.0, 0.0, 10.0]), np.inf
    still = np.zeros_like(standing_m)
    for _ in range(steps):
        pos = separate_one(goal_m, pos, np.zeros(3), standing_m, P, False, still)
        closest = min(closest, float(np.hypot(*(standing_m[:, :2] - pos[:2]).T).min()))
    return pos, closest


def _cup(radius_m: float = 3.0, count: int = 9) -> np.ndarray:
    """Standing vehicles round the origin on 225° of a circle, open towards -x, 1.46 m apart."""
    turn = np.linspace(-0.625 * np.pi, 0.625 * np.pi, count)
    return np.column_stack([radius_m * np.cos(turn), radius_m * np.sin(turn), np.full(count, 10.0)])


def test_a_vehicle_in_a_bay_of_standing_vehicles_goes_out_and_round_to_its_goal(monkeypatch) -> None:
    """Its goal lies behind the bay's far side. Sliding along the faces stops in the bay, and
    the right-hand turn walks it along the side and back; the shortest way round the standing
    vehicles leads out of the opening and round, never closer than the distance kept."""
    import covernet.separation as separation

    goal, cup = np.array([7.0, 0.0, 10.0]), _cup()
    assert np.hypot(*np.diff(cup[:, :2], axis=0).T).max() < 2 * REST  # no gap to pass
    pos, closest = _walk_among_standing(goal, cup)
    assert np.hypot(*(pos - goal)[:2]) < 0.01
    assert closest >= REST - 1e-9
    monkeypatch.setattr(separation, "detour_offset", lambda goal_m, standing_m, radius_m: goal_m)
    stuck, _ = _walk_among_standing(goal, cup)
    assert np.hypot(*(stuck - goal)[:2]) > 5.0


def test_the_detour_is_the_straight_line_where_that_keeps_the_distance() -> None:
    cup = _cup()[:, :2]
    radius = REST + DETOUR_SLACK_M
    assert np.array_equal(detour_offset(np.array([-6.0, 0.0]), cup, radius), [-6.0, 0.0])
    assert np.array_equal(detour_offset(np.array([7.0, 0.0]), np.zeros((0, 2)), radius), [7.0, 0.0])
    # one standing on the goal is not in the way to it
    assert np.array_equal(detour_offset(cup[4, :2] + [0.3, 0.0], cup, radius), cup[4, :2] + [0.3, 0.0])
    # walled in: left to the cell and the right-hand turn
    ring = np.column_stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)]) * 2.0
    assert np.array_equal(detour_offset(np.array([6.0, 0.0]), ring, radius), [6.0, 0.0])
    aim = detour_offset(np.array([7.0, 0.0]), cup, radius)
    assert aim[0] < 0.0  # out of the opening first


def _way_exists(goal_xy: np.ndarray, standing_xy: np.ndarray, clear_m: float, cell_m: float = 0.05) -> bool:
    """Whether the origin and ``goal_xy`` are joined by points all ``clear_m`` from every
    standing vehicle (a flood fill on a grid)."""
    lo = np.minimum(goal_xy, 0.0) - 15.0
    xs = np.arange(lo[0], max(goal_xy[0], 0.0) + 15.0, cell_m)
    ys = np.arange(lo[1], max(goal_xy[1], 0.0) + 15.0, cell_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    free = np.ones(gx.shape, dtype=bool)
    for cx, cy in standing_xy:
        free &= (gx - cx) ** 2 + (gy - cy) ** 2 > clear_m**2
    label, _ = ndimage.label(free)
    at = lambda p: label[tuple(np.round((p - lo) / cell_m).astype(int))]  # noqa: E731
    return at(np.zeros(2)) != 0 and at(np.zeros(2)) == at(goal_xy)


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(4, 16))
def test_a_vehicle_reaches_its_goal_among_standing_vehicles_wherever_a_way_exists(
    seed: int, count: int
) -> None:
    """Random crowds of standing vehicles (1.4 m apart or more, as a plan keeps them), a goal
    behind them: wherever a way keeps 1.25 m from all of them, the vehicle gets there, never
    closer than the distance kept to any."""
    rng = np.random.default_rng(seed)
    goal = np.append(rng.uniform(-8.0, 8.0, 2), 10.0)
    standing: list[np.ndarray] = []
    for p in rng.uniform(-7.0, 7.0, (count * 4, 2)):
        kept = [np.zeros(2), goal[:2], *standing]
        if len(standing) < count and np.hypot(*(np.array(kept) - p).T).min() >= P.min_m + P.margin_m:
            standing.append(p)
    crowd = np.column_stack([np.array(standing), np.full(len(standing), 10.0)])
    assume(_way_exists(goal[:2], crowd[:, :2], REST + DETOUR_SLACK_M + 0.1))
    pos, closest = _walk_among_standing(goal, crowd)
    assert np.hypot(*(pos - goal)[:2]) < 0.01
    assert closest >= REST - 1e-9


def test_every_setpoint_stays_inside_its_cell_in_random_crowds() -> None:
    """The projection is exact: cyclic projection onto the faces left about one setpoint in ten
    outside the cell on such crowds (by up to 12 m), closer to a vehicle than its half."""
    rng = np.random.default_rng(0)
    pos, checked = np.array([0.0, 0.0, 10.0]), 0
    for _ in range(2000):
        m = int(rng.integers(1, 12))
        others = np.column_stack([rng.uniform(-6, 6, (m, 2)), np.full(m, 10.0)])
        dist = np.hypot(*others[:, :2].T)
        if dist.min() < REST:
            continue  # a pair already too close: pushed apart, tested above
        vel = np.append(rng.normal(0, 3, 2), 0.0)
        out = separate_one(np.append(rng.normal(0, 12, 2), 10.0), pos, vel, others, P)
        away = -others[:, :2] / dist[:, None]
        room = own_reach_m(P, -(away @ vel[:2]), float(np.hypot(*vel[:2])))
        limit = np.maximum((dist - REST) / 2 - room, 0.0)  # the other closing as fast
        assert (-(away @ out[:2]) <= limit + 1e-6).all()
        checked += 1
    assert checked > 1000


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    count=st.integers(2, 40),
    spread_m=st.sampled_from([3.0, 8.0, 20.0]),
    moving=st.floats(0.0, 1.0),
    reach_m=st.sampled_from([0.0, 0.05, 1.0, 6.0]),
)
def test_the_fleet_version_is_each_agent_s_own(seed, count, spread_m, moving, reach_m) -> None:
    """Bit for bit what separate_one gives each agent from the vehicles its sensor reports, on
    crowds settled (standing, setpoints where they are) and in transit."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack(
        [rng.uniform(-spread_m, spread_m, (count, 2)), rng.choice([10.0, 10.5, 14.0], count)]
    )
    vel = rng.normal(0, 2, (count, 3)) * (rng.uniform(size=(count, 1)) < moving)
    sp = pos + rng.normal(0, 1, (count, 3)) * reach_m
    out = separate_fleet(sp, pos, vel, P)
    a, b = reported_pairs(pos, vel, P)
    near: dict[int, list[int]] = {}
    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        near.setdefault(i, []).append(j)
        near.setdefault(j, []).append(i)
    for i in range(count):
        js = near.get(i, [])
        one = separate_one(sp[i], pos[i], vel[i], pos[js].reshape(-1, 3), P, False, vel[js].reshape(-1, 3))
        assert np.array_equal(out[i], one), (i, out[i], one)


def test_the_sensor_reports_who_can_matter_at_the_two_speeds() -> None:
    """At rest everyone within NEAR_M; a fast pair from farther, as far as its stopping rooms
    and a reading's age need, and never beyond the receiver's range."""
    assert report_radius_m(P, 0.0, 0.0) == pytest.approx(NEAR_M)
    fast = report_radius_m(P, 8.0, 0.0)
    assert fast == pytest.approx(REST + 2 * stop_room_m(P, 8.0) + P.horizon_s * 8.0 + 1.0)
    assert report_radius_m(P, 30.0, 30.0) == pytest.approx(P.sense_m)
    pos = np.array([[0.0, 0, 10], [11.0, 0, 10], [30.0, 0, 10], [45.0, 0, 10]])
    still = np.zeros((4, 3))
    a, b = reported_pairs(pos, still, P)
    assert len(a) == 0  # 11 m and more apart, all at rest
    moving = np.array([[8.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    a, b = reported_pairs(pos, moving, P)  # 42.1 m at 8 m/s
    level = pos.copy()
    level[1, 2] = 13.0  # one 3 m higher is at another level: not reported
    assert {(int(x), int(y)) for x, y in zip(*reported_pairs(level, moving, P), strict=True)} == {(0, 2)}
    assert {(int(x), int(y)) for x, y in zip(a, b, strict=True)} == {(0, 1), (0, 2)}


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        SeparationParams(min_m=0.0)
    with pytest.raises(ValueError, match="sense_m"):
        SeparationParams(min_m=1.0, margin_m=0.2, sense_m=2.1)


def _dry_run(targets: Targets, separation: SeparationParams | None):
    fleet = load(REPO / "deploy" / "fleet.toml")
    p = plan_for(fleet, targets, keep_clear=separation is not None)
    flight = fly(fleet, targets, 50.0, law_alone=separation is None)
    err = metrics.max_error(flight.positions, p.desired_positions)
    sep = metrics.min_separation(flight.t_s, flight.positions, horizontal=True)
    return metrics.settle_time(flight.t_s, err, 0.1), sep.distance_m


#: Seconds to 0.1 m of the plan the shaped dry run of each built-in map must keep within (about
#: 25 % over what it measured: ellipse 14.6, triangle 15.8, uniform-like random 17.5, circles
#: 36.3; the law alone 14.5, 15.7, 16, 23.8). Circles is the slow one: its zones hold few
#: targets, so a follower's centroid jumps by metres until its in-neighbours are exactly in
#: place, and the cells slow the crowded transit that gets them there.
SETTLE_LIMIT_S = {"ellipse": 19.0, "triangle": 20.0, "random": 22.0, "circles": 45.0}


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["ellipse", "circles", "triangle", "random"])
def test_the_default_mission_keeps_one_metre_and_still_converges(shape: str) -> None:
    fleet = load(REPO / "deploy" / "fleet.toml")
    # the defaults, but braking at the sitl's WPNAV_ACCEL
    assert fleet.mission.separation == SeparationParams(brake_m_s2=5.0)
    if shape == "random":
        rng = np.random.default_rng(11)
        targets = Targets(
            np.column_stack([rng.uniform(-45, 45, (400, 2)), np.zeros(400)]), rng.uniform(0.1, 1, 400)
        )
    else:
        targets = builtin_for(shape, fleet.mission, fleet.network, 500, 1)
    settle_s, min_sep_m = _dry_run(targets, fleet.mission.separation)
    assert min_sep_m >= 1.0, f"{shape}: {min_sep_m:.3f} m"
    assert settle_s is not None and settle_s <= SETTLE_LIMIT_S[shape], f"{shape}: {settle_s}"


@pytest.mark.slow
def test_the_law_as_written_comes_too_close_on_circles() -> None:
    """What the separation is for: the paper's law alone passes within 0.1 m of a vehicle."""
    fleet = load(REPO / "deploy" / "fleet.toml")
    targets = builtin_for("circles", fleet.mission, fleet.network, 500, 1)
    _, min_sep_m = _dry_run(targets, None)
    assert min_sep_m < 0.5


def _bridge_at(pos_m, vel_m_s, sim_time_s: float, wall_s: float):
    """A bridge of the default mission that has heard its vehicle once (no link traffic)."""
    from agent_bridge.policy import BridgePolicy
    from gcs.mission import mission_for

    bridge = BridgePolicy(41)
    bridge.mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 1, "coverage")
    bridge.pos_m, bridge.vel_m_s = np.array(pos_m, float), np.array(vel_m_s, float)
    bridge.sim_time_s, bridge.position_wall = sim_time_s, wall_s
    return bridge


def test_the_bridge_carries_every_position_forward_to_the_moment_it_sends() -> None:
    """The reading is 0.3 s old and the other vehicle moves away at 0.5 m/s: where it was
    (1.0 m) is inside the distance kept (1.1 m), where it is now (1.15 m) is not."""
    from fleet.codecs import Nearby

    bridge = _bridge_at([0, 0, 10], [0, 0, 0], sim_time_s=10.0, wall_s=100.0)
    sp = np.array([0.0, 0.0, 10.0])
    other = (np.array([[1.0, 0, 10]]), np.array([[0.5, 0, 0]]))
    bridge.nearby = Nearby(6, 10.0, *other)
    assert bridge.separated(sp, now_wall=100.0)[0] == pytest.approx((1.0 - REST) / 2)
    bridge.nearby = Nearby(6, 9.8, *other)
    assert np.array_equal(bridge.separated(sp, now_wall=100.1), sp)  # 0.2 s + 0.1 s since
    assert bridge.separation_acts == 1


def test_the_bridge_brakes_on_a_too_old_reading_and_counts_it(caplog) -> None:
    from agent_bridge.policy import NEARBY_HOLD_S
    from fleet.codecs import Nearby

    bridge = _bridge_at([0, 0, 10], [2.0, 0, 0], sim_time_s=10.0, wall_s=100.0)
    sp = np.array([5.0, 0.0, 12.0])
    near = (np.array([[0.0, 6.0, 10]]), np.zeros((1, 3)))
    far = (np.array([[0.0, 20.0, 10]]), np.zeros((1, 3)))
    nobody = (np.zeros((0, 3)), np.zeros((0, 3)))
    # the sensor sends one empty reading when the last vehicle leaves: true however old
    bridge.nearby = Nearby(6, 10.0 - 5 * NEARBY_HOLD_S, *nobody)
    assert np.array_equal(bridge.separated(sp, 100.0), sp)
    bridge.nearby = Nearby(6, 10.0 - NEARBY_HOLD_S - 0.05, *near)
    with caplog.at_level("WARNING", logger="agent_bridge.policy"):
        held = bridge.separated(sp, 100.0)
        bridge.separated(sp, 100.0)
    # who is near now is not known: brake where the vehicle is, at the setpoint's altitude
    assert held == pytest.approx([0.0, 0.0, 12.0])
    assert bridge.nearby_stale == 2
    assert sum("proximity reading" in r.getMessage() for r in caplog.records) == 1  # once a spell
    bridge.nearby = Nearby(6, 10.0, *far)
    assert np.array_equal(bridge.separated(sp, 100.0), sp)  # fresh again, nobody in range
    assert bridge.nearby_stale == 2


@pytest.mark.slow
def test_a_dense_fleet_does_not_run_away(tmp_path) -> None:
    """489 agents in the default square (5 layers, 500 targets: many crowded zones). With
    pushes that grew with the closing speed, they fed on themselves and the fleet left for
    hundreds of kilometres within 8 s of the dry run; a cell sends nobody back by more than
    half the shortfall of a pair too close, and everyone stays near the square."""
    text = (REPO / "deploy" / "fleet.toml").read_text().replace("layers = 3 ", "layers = 5 ", 1)
    (tmp_path / "fleet.toml").write_text(text)
    fleet = load(tmp_path / "fleet.toml")
    m = fleet.mission
    assert fleet.network.n_agents == 489
    flight = simulate(
        fleet.network,
        fleet.targets(),
        m.leader_gains,
        fleet.spawn_positions(),
        duration_s=8.0,
        follower_gains=m.follower_gains,
        separation=m.separation,
    )
    assert np.isfinite(flight.positions).all()
    assert np.abs(flight.positions[..., :2]).max() < 80.0


def test_a_hold_point_is_only_pushed_away_from_a_vehicle_too_close() -> None:
    """Holding for a lost gcs, a vehicle brakes to a fixed point; the cell does not cut it
    (cut again and again it let a core leader drift metres), a pair too close is pushed apart."""
    from fleet.codecs import Nearby

    bridge = _bridge_at([0, 0, 10], [3.0, 0, 0], sim_time_s=10.0, wall_s=100.0)
    bridge.status, bridge.hold_setpoint = "gcs-lost", np.array([1.8, 0.0, 10.0])
    bridge.nearby = Nearby(6, 10.0, np.array([[3.0, 0, 10]]), np.zeros((1, 3)))
    assert np.array_equal(bridge.separated(bridge.hold_setpoint, now_wall=100.0), bridge.hold_setpoint)
    bridge.nearby = Nearby(6, 10.0, np.array([[0.8, 0, 10]]), np.zeros((1, 3)))
    assert bridge.separated(bridge.hold_setpoint, now_wall=100.0)[0] == pytest.approx(-(REST - 0.8) / 2)


def test_the_speed_cap_keeps_a_setpoint_within_its_braking_distance() -> None:
    """The sensor's range caps every setpoint (12.9 m/s for 100 m), max_speed_m_s lower; a hold
    point is not capped."""
    pos = np.array([0.0, 0.0, 10.0])
    far = np.array([30.0, 40.0, 12.0])
    nobody = np.zeros((0, 3))
    for params, speed in ((P, range_speed_m_s(P)), (SeparationParams(max_speed_m_s=3.5), 3.5)):
        assert params.speed_cap_m_s == pytest.approx(speed)
        capped = separate_one(far, pos, np.zeros(3), nobody, params)
        reach_m = speed**2 / (2 * params.brake_m_s2)
        assert np.hypot(*capped[:2]) == pytest.approx(reach_m)
        assert np.allclose(capped[:2] / reach_m, [0.6, 0.8]) and capped[2] == 12.0  # same way, same altitude
        near = np.array([1.0, 1.0, 10.0])
        assert np.array_equal(separate_one(near, pos, np.zeros(3), nobody, params), near)
        assert np.array_equal(separate_one(far, pos, np.zeros(3), nobody, params, holding=True), far)
        # the dry run caps every vehicle, near anyone or not
        fleet = separate_fleet(
            np.array([far, far]), np.array([pos, pos + np.array([100.0, 0.0, 0.0])]), np.zeros((2, 3)), params
        )
        assert np.hypot(*(fleet[1, :2] - [100.0, 0.0])) == pytest.approx(reach_m)


def test_the_range_speed_is_the_speed_whose_report_radius_is_the_range() -> None:
    for sense in (8.0, 30.0, 60.0, 200.0):
        params = SeparationParams(sense_m=sense)
        v = range_speed_m_s(params)
        if sense > NEAR_M:
            assert report_radius_m(params, v, v) == pytest.approx(sense)
            assert report_radius_m(params, 0.9 * v, 0.9 * v) < sense
    # above what the vehicles fly (12.4 m/s): no cap in practice
    assert range_speed_m_s(P) == pytest.approx(12.93, abs=0.01)
    assert range_speed_m_s(SeparationParams(sense_m=8.0)) == pytest.approx(1.87, abs=0.01)
    with pytest.raises(ValueError, match="max_speed_m_s"):
        SeparationParams(max_speed_m_s=-1.0)
