"""The world sensor: a sitl process serves ``covernet/<fleet>/world/targets`` through a real Zenoh
router on loopback, answering a zone's targets, regenerated stand-ins for an empty zone, and
an error for a bad query."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh
from support import Process, free_tcp_port, free_udp_base, write_fleet

from covernet import geometry
from fleet import keys
from fleet.codecs import ZoneQuery, ZoneTargets
from fleet.fleetfile import load
from fleet.zsession import client_config, router_config


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[zenoh.Session, str]]:
    tmp = tmp_path_factory.mktemp("world")
    router_port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{router_port}"
    router = zenoh.open(router_config([endpoint]))
    fleet_path = write_fleet(
        tmp / "fleet.toml", free_udp_base(9), layers=1, name="worldtest", router_port=router_port
    )
    proc = Process(["-m", "sitl.cli", "--fleet", str(fleet_path), "--speedup", "1"], tmp / "sitl.log")
    session = zenoh.open(client_config(endpoint))
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            alive = list(session.liveliness().get(keys.alive("worldtest", "sitl"), timeout=1.0))
            if any(r.ok is not None for r in alive):
                break
            time.sleep(0.2)
        else:
            raise AssertionError(proc.log())
        yield session, str(fleet_path)
    finally:
        session.close()
        assert proc.stop() == 0, proc.log()
        router.close()


def ask(session: zenoh.Session, payload: bytes) -> list:
    return list(session.get(keys.world_targets("worldtest"), payload=payload, timeout=5.0))


def test_zone_answer_holds_exactly_the_targets_inside(world) -> None:
    session, fleet_path = world
    targets = load(fleet_path).targets()
    zone = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 40.0]])
    replies = ask(session, ZoneQuery(zone).encode())
    assert len(replies) == 1 and replies[0].ok is not None
    answer = ZoneTargets.decode(replies[0].ok.payload.to_bytes())
    inside = geometry.inside(geometry.barycentric_in(targets.positions[:, :2], zone))
    assert not answer.regenerated
    assert len(answer.positions) == int(inside.sum()) > 0
    np.testing.assert_allclose(np.sort(answer.positions[:, 0]), np.sort(targets.positions[inside, 0]))
    # a margin widens the zone
    wide = ZoneTargets.decode(ask(session, ZoneQuery(zone, margin_m=5.0).encode())[0].ok.payload.to_bytes())
    assert len(wide.positions) > len(answer.positions)


def test_empty_zone_is_answered_with_regenerated_targets(world) -> None:
    session, _ = world
    zone = np.array([[45.0, 45.0], [49.0, 45.0], [45.0, 49.0]])  # a corner the ellipse never reaches
    answer = ZoneTargets.decode(ask(session, ZoneQuery(zone).encode())[0].ok.payload.to_bytes())
    assert answer.regenerated and len(answer.positions) > 0
    assert (geometry.barycentric_in(answer.positions[:, :2], zone) > 0).all()
    assert (answer.intensity > 0).all() and answer.intensity.max() == pytest.approx(1.0)


def test_a_zone_with_targets_only_on_its_boundary_is_regenerated_as_in_the_plan() -> None:
    """Asked for the zone itself, a zone whose targets lie on its faces and vertices counts
    none of them (covernet.geometry.counted): the answer is its regeneration, which is what
    the plan used; a widened query still returns the targets, for a moving zone."""
    from covernet.targets import Targets
    from fleet.codecs import ZoneQuery
    from sitl.world import TargetSensor

    zone = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    on_faces = np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 5.0, 0.0], [30.0, 30.0, 0.0]])
    world = TargetSensor(Targets(on_faces, np.ones(4)), 2, epsilon=1e-3)
    exact = world.sense(ZoneQuery(zone, 0.0))
    assert exact.regenerated and (geometry.barycentric_in(exact.positions[:, :2], zone) > 0.0).all()
    wide = world.sense(ZoneQuery(zone, 2.0))
    assert not wide.regenerated and len(wide.positions) == 3
    one_inside = TargetSensor(Targets(np.vstack([on_faces, [[2.0, 2.0, 0.0]]]), np.ones(5)), 2, epsilon=1e-3)
    assert not one_inside.sense(ZoneQuery(zone, 0.0)).regenerated  # one inside: the targets
    # asked for its regeneration (a zone short of one target's worth blends it in): the
    # regeneration of the zone itself, the one the plan computes, whatever it holds
    asked = one_inside.sense(ZoneQuery(zone, 0.0, regenerate=True))
    assert asked.regenerated
    expect_pts, expect_inten = one_inside.regenerator.samples(zone)
    np.testing.assert_allclose(asked.positions[:, :2], expect_pts)
    np.testing.assert_allclose(asked.intensity, expect_inten)
    assert ZoneQuery.decode(ZoneQuery(zone, 0.0, regenerate=True).encode()).regenerate
    assert not ZoneQuery.decode(ZoneQuery(zone, 0.0).encode()).regenerate


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"not json",
        b'{"zone": [[0, 0], [1, 0]]}',
        b'{"zone": [[0, 0], [1, 0], [0, "x"]]}',
        b'{"zone": [[0, 0], [1e300, 0], [0, 1]]}',
        b"[1, 2, 3]",
        b'{"zone": [[0, 0], [1, 0], [0, 1]], "regenerate": "yes"}',
    ],
)
def test_bad_queries_get_an_error_not_silence(world, payload: bytes) -> None:
    session, _ = world
    replies = ask(session, payload)
    assert len(replies) == 1 and replies[0].ok is None
    assert b"bad zone query" in replies[0].err.payload.to_bytes()
    # and the sensor still answers a good query afterwards
    good = ask(session, ZoneQuery(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])).encode())
    assert good[0].ok is not None


def test_the_separation_watch_keeps_the_true_closest_level_pair() -> None:
    from sitl.world import SeparationWatch, level_pairs

    pos = np.array([[0.0, 0.0, 10.0], [1.5, 0.0, 10.0], [0.0, 0.2, 0.0], [5.0, 5.0, 10.0]])
    airborne = pos[:, 2] > 0.5
    a, b = level_pairs(pos, airborne, 3.0, 2.0)
    assert sorted(zip(a.tolist(), b.tolist(), strict=True)) == [(0, 1)]  # vehicle 2 is on the ground below
    watch = SeparationWatch([11, 12, 13, 14])
    watch.update(1.0, pos, airborne)
    pos2 = pos.copy()
    pos2[1, 0] = 0.9
    watch.update(2.0, pos2, airborne)
    watch.update(3.0, pos, airborne)  # farther again: the minimum stays
    assert watch.report() == {
        "min_separation_m": 0.9,
        "min_separation_t_s": 2.0,
        "min_separation_agents": [11, 12],
    }


def test_proximity_readings_while_someone_is_near_then_one_empty_reading() -> None:
    from covernet.separation import SeparationParams
    from fleet.codecs import Nearby
    from sitl.world import ProximityService

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = zenoh.open(router_config([endpoint]))
    sensor_side = zenoh.open(client_config(endpoint))
    bridge_side = zenoh.open(client_config(endpoint))
    got: list[Nearby] = []
    sub = bridge_side.declare_subscriber(
        keys.world_nearby("prox", 2), lambda s: got.append(Nearby.decode(s.payload.to_bytes(), 2))
    )
    try:
        time.sleep(0.5)
        service = ProximityService(sensor_side, "prox", [1, 2, 3], SeparationParams())
        vel = np.zeros((3, 3))
        airborne = np.ones(3, dtype=bool)
        near = np.array([[0.0, 0, 10], [3.0, 0, 10], [50.0, 0, 10]])
        apart = np.array([[0.0, 0, 10], [20.0, 0, 10], [50.0, 0, 10]])
        fast = np.array([[0.0, 0, 0], [0.0, 0, 0], [-10.0, 0, 0]])

        def heard(position: np.ndarray, velocity: np.ndarray, start_s: float, reporting: int) -> list[Nearby]:
            """Readings 50 ms apart in simulated time, as the sitl sends them, until agent 2 hears
            one (a reading may be dropped under congestion by design: the next replaces it)."""
            before, t = len(got), start_s
            deadline = time.monotonic() + 5
            while len(got) == before and time.monotonic() < deadline:
                assert service.publish(t, position, velocity, airborne) == reporting
                t = round(t + 0.05, 3)
                time.sleep(0.05)
            time.sleep(0.2)
            return got[before:]

        readings = heard(near, vel, 1.0, 2)  # agents 1 and 2 see each other
        assert readings and all(np.allclose(r.pos_m, [[0.0, 0, 10]]) for r in readings)
        assert all(r.ids.tolist() == [1] for r in readings)
        # nobody near any more: one empty reading, sent so that it arrives, then nothing
        assert service.publish(2.0, apart, vel, airborne) == 0
        deadline = time.monotonic() + 5
        while not (got and got[-1].sim_time_s == 2.0) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got[-1].sim_time_s == 2.0 and len(got[-1].pos_m) == 0 and got[-1].ids.tolist() == []
        count = len(got)
        assert service.publish(2.05, apart, vel, airborne) == 0
        time.sleep(0.3)
        assert len(got) == count
        # agent 3 flying at 10 m/s towards the others: 50 m is within its stopping rooms
        readings = heard(apart, fast, 3.0, 3)  # 1 sees 3 (50 m), 2 sees 3 (30 m)
        assert readings and all(r.ids.tolist() == [3] for r in readings)
        assert all(np.allclose(r.vel_m_s, [[-10.0, 0, 0]]) for r in readings)
        service.close()
    finally:
        sub.undeclare()
        bridge_side.close()
        sensor_side.close()
        router.close()


def test_a_session_without_shared_memory_gets_large_answers_whole() -> None:
    """A bridge's session keeps Zenoh's shared memory out (``shared_memory=False``): a peer on
    the same host that would send a large answer through its pool sends it a copy, intact."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    conf = client_config(endpoint, shared_memory=False)
    assert conf.get_json("transport/shared_memory/enabled") == "false"
    router = zenoh.open(router_config([endpoint]))
    sensor_side = zenoh.open(client_config(endpoint))
    bridge_side = zenoh.open(conf)
    answer = np.random.default_rng(5).bytes(200_000)  # far above Zenoh's 3 KB shared-memory threshold
    queryable = sensor_side.declare_queryable("prox/answer", lambda q: q.reply("prox/answer", answer))
    try:
        time.sleep(0.5)
        replies = [r for r in bridge_side.get("prox/answer", timeout=5.0) if r.ok is not None]
        assert [r.ok.payload.to_bytes() for r in replies] == [answer]
    finally:
        queryable.undeclare()
        bridge_side.close()
        sensor_side.close()
        router.close()
