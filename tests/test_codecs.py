"""The Zenoh payload codecs (fleet/codecs.py): round trips, and every hostile payload a clean
CodecError (never another exception)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from covernet.separation import SeparationParams
from fleet.codecs import AgentState, CodecError, Coverage, Mission, Nearby, ZoneQuery, ZoneTargets
from fleet.fleetfile import load
from gcs.mission import mission_for

HOSTILE = [
    b"",
    b"\x00\xff\xfe",
    b"not json",
    b"[]",
    b"{}",
    b"[" * 100_000,
    b"[" * 5_000 + b"]" * 5_000,
    b"9" * 2_000_000,
    b'{"id": 5',
    b'{"id": 1e400}',
    b'{"id": 5, "t": NaN}',
    json.dumps({"id": 5, "pos": [math.inf, 0, 0]}).encode(),
    json.dumps({"id": [5], "weights": {"1": "x"}}).encode(),
]
DECODERS = [
    AgentState.decode,
    Coverage.decode,
    Mission.decode,
    Nearby.decode,
    ZoneQuery.decode,
    ZoneTargets.decode,
]


@pytest.mark.parametrize("decode", DECODERS, ids=lambda d: d.__qualname__)
@pytest.mark.parametrize("payload", HOSTILE, ids=range(len(HOSTILE)))
def test_hostile_payloads_are_codec_errors(decode, payload: bytes) -> None:
    with pytest.raises(CodecError):
        decode(payload)


def test_round_trips() -> None:
    st = AgentState(7, 2, 12.5, 1.7e9, (1.0, -2.0, 10.0), (0.1, 0.0, -0.2), "active", 3)
    assert AgentState.decode(st.encode(), expected_id=7) == st
    with pytest.raises(CodecError):
        AgentState.decode(st.encode(), expected_id=8)
    cov = Coverage(7, 12.5, {1: 0.25, 2: 0.75}, 12, "ok", (1.0, 2.0, 10.0), "active", 1.5, 400)
    assert Coverage.decode(cov.encode()) == cov
    near = Nearby(7, 3.0, np.array([[1.0, 2.0, 10.0]]), np.array([[0.5, 0.0, 0.0]]))
    back = Nearby.decode(near.encode(), expected_id=7)
    assert np.allclose(back.pos_m, near.pos_m) and np.allclose(back.vel_m_s, near.vel_m_s)
    assert back.ids is None  # a reading without ids (an older sitl): no placement from it
    named = replace(near, ids=np.array([12]))
    assert Nearby.decode(named.encode(), expected_id=7).ids.tolist() == [12]
    for bad in ('"ids":[1,2]', '"ids":["12"]', '"ids":[true]', '"ids":[-1]', '"ids":3'):
        payload = named.encode().decode().replace('"ids":[12]', bad).encode()
        with pytest.raises(CodecError, match="ids"):
            Nearby.decode(payload)
    m = mission_for(load(), 3, "coverage")
    assert m.separation == SeparationParams()
    assert Mission.decode(m.encode()) == m
    capped = replace(m, separation=SeparationParams(max_speed_m_s=3.5))
    assert Mission.decode(capped.encode()).separation.max_speed_m_s == 3.5
    # a mission from a gcs that does not know the cap yet flies without one
    doc = json.loads(m.encode())
    del doc["separation"]["max_speed_m_s"]
    assert Mission.decode(json.dumps(doc).encode()).separation == SeparationParams()
    # the centroid's form travels with the mission (the plan's and the flight's are one)
    assert m.centroid == "weighted" and "centroid" not in json.loads(m.encode())
    counted = replace(m, centroid="count")
    assert Mission.decode(counted.encode()).centroid == "count"
    doc = json.loads(counted.encode())
    doc["centroid"] = "median"
    with pytest.raises(CodecError, match="centroid"):
        Mission.decode(json.dumps(doc).encode())


def test_the_gcs_loss_policy_travels_with_the_mission_and_a_bad_one_is_refused() -> None:
    from dataclasses import replace

    from support import REPO

    mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 3, "coverage")
    assert mission.on_gcs_loss == "continue"
    assert b"on_gcs_loss" not in mission.encode()  # the default is left out of the payload
    held = replace(mission, on_gcs_loss="hold")
    assert Mission.decode(held.encode()).on_gcs_loss == "hold"
    doc = json.loads(held.encode())
    doc["on_gcs_loss"] = "land"
    with pytest.raises(CodecError, match="on_gcs_loss"):
        Mission.decode(json.dumps(doc).encode())
