"""The Zenoh payload codecs (fleet/codecs.py): round trips, and every hostile payload a clean
CodecError (never another exception)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covernet.separation import SeparationParams
from fleet import keys
from fleet.codecs import (
    AgentState,
    CodecError,
    Coverage,
    Mission,
    Nearby,
    ZoneQuery,
    ZoneTargets,
)
from fleet.fleetfile import load
from fleet.ids import MAX_AGENT_ID, parse_agent_id
from fleet.schemas import json_schema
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
    assert m.separation == SeparationParams(brake_m_s2=5.0)  # the default mission's
    assert Mission.decode(m.encode()) == m
    capped = replace(m, separation=SeparationParams(max_speed_m_s=3.5))
    assert Mission.decode(capped.encode()).separation.max_speed_m_s == 3.5
    # a mission from a gcs that does not know the cap yet flies without one
    doc = json.loads(m.encode())
    del doc["separation"]["max_speed_m_s"]
    assert Mission.decode(json.dumps(doc).encode()).separation == m.separation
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


# --- fuzzing every decoder: only its CodecError, whatever the bytes ------------------------------

_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner, max_size=6),
    max_leaves=40,
)
_HOSTILE_KEYS = st.sampled_from(["²", "³", "١٢", "0", "-1", "+7", " 7", "7_0", "9" * 5000, "1e3", "", "7"])


def _valid_documents() -> list[tuple[object, dict]]:
    """(decoder, a valid document) of every JSON payload."""
    mission = mission_for(load(), 3, "coverage")
    state = AgentState(7, 2, 12.5, 1.7e9, (1.0, -2.0, 10.0), (0.1, 0.0, -0.2), "active", 3)
    cov = Coverage(7, 12.5, {1: 0.25, 2: 0.75}, 12, "ok", (1.0, 2.0, 10.0), "active", 1.5, 400)
    near = Nearby(7, 3.0, np.array([[1.0, 2.0, 10.0]]), np.array([[0.5, 0.0, 0.0]]), np.array([12]))
    query = ZoneQuery(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]), 1.0)
    return [
        (decode, json.loads(obj.encode()))
        for decode, obj in [
            (Mission.decode, mission),
            (AgentState.decode, state),
            (Coverage.decode, cov),
            (Nearby.decode, near),
            (ZoneQuery.decode, query),
        ]
    ]


_VALID = _valid_documents()


def _only_codec_errors(decode, payload: bytes) -> None:
    try:
        decode(payload)
    except CodecError:
        pass


def _mutate(doc: object, path: list[int], value: object, key: str) -> object:
    """``doc`` with one node, chosen by ``path``, replaced by ``value`` (or a dict's key renamed)."""
    if not path or not isinstance(doc, (dict, list)) or not doc:
        return value
    if isinstance(doc, dict):
        keys = sorted(doc)
        k = keys[path[0] % len(keys)]
        out = dict(doc)
        if len(path) == 1 and path[0] % 3 == 0:
            out[key] = out.pop(k)  # the key itself is hostile ("²", 5,000 digits)
        else:
            out[k] = _mutate(doc[k], path[1:], value, key)
        return out
    i = path[0] % len(doc)
    return [*doc[:i], _mutate(doc[i], path[1:], value, key), *doc[i + 1 :]]


@settings(max_examples=400, deadline=None)
@given(
    which=st.integers(0, len(_VALID) - 1),
    path=st.lists(st.integers(0, 50), min_size=1, max_size=5),
    value=_JSON,
    key=_HOSTILE_KEYS,
)
def test_every_decoder_raises_only_its_codec_error_on_mutated_documents(
    which: int, path: list[int], value: object, key: str
) -> None:
    decode, doc = _VALID[which]
    payload = json.dumps(_mutate(doc, path, value, key)).encode()
    _only_codec_errors(decode, payload)
    if decode in (AgentState.decode, Coverage.decode, Nearby.decode):
        _only_codec_errors(lambda p: decode(p, expected_id=7), payload)


@settings(max_examples=300, deadline=None)
@given(
    decode=st.sampled_from(DECODERS),
    payload=st.binary(max_size=300) | _JSON.map(lambda v: json.dumps(v).encode()),
)
def test_every_decoder_raises_only_its_codec_error_on_any_bytes(decode, payload: bytes) -> None:
    _only_codec_errors(decode, payload)


@given(text=st.text(alphabet=st.characters(blacklist_characters="/"), max_size=30) | _HOSTILE_KEYS)
def test_agent_ids_in_keys_are_plain_digits_or_nothing(text: str) -> None:
    got = parse_agent_id(text)
    assert got is None or (1 <= got <= MAX_AGENT_ID and str(got) == text)
    assert keys.agent_id_of(f"covernet/f/agent/{text}/state") == got
    assert parse_agent_id("²") is None and parse_agent_id("9" * 5000) is None and parse_agent_id("41") == 41


def test_a_mission_s_rate_is_bounded_on_the_wire() -> None:
    doc = json.loads(mission_for(load(), 3, "coverage").encode())
    for rate in (1e-300, 0.5, 101.0, 1e300):
        doc["setpoint_rate_hz"] = rate
        with pytest.raises(CodecError, match="setpoint_rate_hz"):
            Mission.decode(json.dumps(doc).encode())
    doc["setpoint_rate_hz"] = 20.0
    doc["agents"]["²"] = doc["agents"].pop("7")
    with pytest.raises(CodecError, match="agents"):
        Mission.decode(json.dumps(doc).encode())


def test_a_zone_of_mixed_dimensions_and_a_large_query_are_codec_errors() -> None:
    with pytest.raises(CodecError, match="mixed dimension"):
        ZoneQuery.decode(json.dumps({"zone": [[0, 0], [1, 0, 0], [0, 1]]}).encode())
    big = json.dumps({"zone": [[0, 0], [1, 0], [0, 1]], "pad": "x" * 10_000}).encode()
    with pytest.raises(CodecError, match="at most"):
        ZoneQuery.decode(big)


def test_a_report_is_only_believed_on_its_own_agent_s_key() -> None:
    cov = Coverage(7, 12.5, {1: 0.25, 2: 0.75}, 12, "ok", (1.0, 2.0, 10.0), "active", 1.5, 400)
    assert Coverage.decode(cov.encode(), expected_id=7) == cov
    with pytest.raises(CodecError, match="agent 8's key"):
        Coverage.decode(cov.encode(), expected_id=8)
    for key in ("\u00b3", "9" * 5000, "+1", " 1"):  # the weight key that ended gcs up
        with pytest.raises(CodecError, match="weights"):
            Coverage.decode(cov.encode().replace(b'"1":', json.dumps(key).encode() + b":"))


_GENERATED = {
    Mission.decode: json.loads(json_schema("covernet.Mission")),
    AgentState.decode: json.loads(json_schema("covernet.AgentState")),
    Coverage.decode: json.loads(json_schema("covernet.Coverage")),
}


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    which=st.sampled_from([i for i, (d, _) in enumerate(_VALID) if d in _GENERATED]),
    path=st.lists(st.integers(0, 50), min_size=1, max_size=4),
    value=_JSON,
    key=_HOSTILE_KEYS,
)
def test_what_a_typed_decoder_accepts_its_generated_schema_accepts(
    which: int, path: list[int], value: object, key: str
) -> None:
    """One definition: a message the fleet takes in (and so records) is valid by the JSON schema
    its log channel carries, before and after a round trip."""
    decode, doc = _VALID[which]
    schema = _GENERATED[decode]
    jsonschema.validate(doc, schema)
    mutated = _mutate(doc, path, value, key)
    try:
        message = decode(json.dumps(mutated).encode())
    except CodecError:
        return
    jsonschema.validate(mutated, schema)
    jsonschema.validate(json.loads(message.encode()), schema)


def test_generated_schemas_refuse_what_the_decoders_refuse() -> None:
    state = json.loads(
        AgentState(7, 2, 12.5, 1.7e9, (1.0, -2.0, 10.0), (0.1, 0.0, -0.2), "active", 3).encode()
    )
    schema = _GENERATED[AgentState.decode]
    for field, bad in (("status", "flying"), ("id", 0), ("pos", [1.0, 2.0]), ("rej", -1), ("v", True)):
        with pytest.raises(CodecError, match=field):
            AgentState.decode(json.dumps({**state, field: bad}).encode())
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**state, field: bad}, schema)
