"""The named states (fleet/states.py): one source for every program, equal to the strings and
numbers on the wire."""

from __future__ import annotations

import json

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from covernet.law import STATE_NAMES
from fleet.codecs import PHASES, AgentState
from fleet.states import BridgeStatus, CopterMode, MissionPhase, ZoneState, mode_name
from gcs.daemon import STAGES
from sitl.autopilot import MODE_NAMES


def test_copter_modes_are_pymavlinks_and_named_as_ardupilot_names_them() -> None:
    for mode in CopterMode:
        assert mode == getattr(mavlink2, f"COPTER_MODE_{mode.name}")
        assert mode_name(mode) == mode.name
    assert mode_name(99) == "99" and mode_name(-1) == "-1"
    assert set(MODE_NAMES) <= set(CopterMode)  # the sitl flies no mode the gcs cannot name


def test_states_travel_as_their_plain_strings() -> None:
    state = AgentState(3, 1, 0.0, 0.0, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0), BridgeStatus.GCS_LOST)
    assert json.loads(state.encode())["status"] == "gcs-lost"
    assert AgentState.decode(state.encode()).status == "gcs-lost"
    assert PHASES == tuple(MissionPhase) and "coverage" in PHASES
    assert {str(v) for v in STATE_NAMES.values()} < {s.value for s in ZoneState}


def test_the_bring_up_runs_every_stage_once_in_order() -> None:
    assert [s.name for s in STAGES] == ["probe", "links", "guided", "arm", "takeoff", "coverage"]
