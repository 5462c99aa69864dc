"""One bridge's reaction to its ground station going and coming back (agent_bridge/policy.py),
as the fleet file's ``mission.on_gcs_loss`` says; the live fleet test kills a real gcs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support import REPO

from agent_bridge.policy import GCS_LOSS_S, BridgePolicy
from fleet.fleetfile import load
from gcs.mission import mission_for


def _leader(policy: str) -> BridgePolicy:
    """Leader 1 of the default mission, its vehicle heard a moment ago (no link traffic)."""
    bridge = BridgePolicy(1)
    mission = mission_for(load(REPO / "deploy" / "fleet.toml"), 1, "coverage")
    bridge.set_mission(replace(mission, on_gcs_loss=policy))
    bridge.pos_m, bridge.position_wall = np.array([3.0, 4.0, 10.0]), 100.0
    return bridge


def test_with_hold_the_bridge_holds_where_it_is_once_the_gcs_is_gone_long_enough() -> None:
    bridge = _leader("hold")
    target = np.array(bridge.spec.target)
    setpoint, _ = bridge.decide(100.0)
    assert np.array_equal(setpoint, target) and bridge.status == "active"
    bridge.gcs_lost_wall = 100.0
    setpoint, _ = bridge.decide(100.0 + GCS_LOSS_S * 0.5)
    assert np.array_equal(setpoint, target)  # a blink of the gcs is not a loss
    bridge.pos_m, bridge.position_wall = np.array([5.0, 6.0, 10.0]), 100.0 + GCS_LOSS_S
    bridge.vel_m_s = np.array([2.5, 0.0, 0.0])  # stops 1.25 m on, braking at 2.5 m/s²
    setpoint, _ = bridge.decide(100.0 + GCS_LOSS_S + 0.1)
    assert np.allclose(setpoint, [6.25, 6.0, 10.0])
    assert bridge.status == "gcs-lost"
    bridge.pos_m = np.array([5.2, 6.0, 10.0])  # braking on: the held point does not follow
    assert np.allclose(bridge.decide(100.0 + GCS_LOSS_S + 0.2)[0], [6.25, 6.0, 10.0])
    bridge.gcs_lost_wall = None
    setpoint, _ = bridge.decide(100.0 + GCS_LOSS_S + 0.3)
    assert np.array_equal(setpoint, target) and bridge.status == "active"


@pytest.mark.parametrize("phase", ["coverage", "standby"])
def test_with_continue_or_outside_coverage_the_gcs_loss_changes_nothing(phase: str) -> None:
    bridge = _leader("continue")
    bridge.set_mission(bridge.mission.with_phase(phase))
    before = bridge.decide(100.0)
    bridge.gcs_lost_wall = 90.0
    after = bridge.decide(100.0)
    assert (before[0] is None) == (after[0] is None)
    if before[0] is not None:
        assert np.array_equal(before[0], after[0])
    assert bridge.status != "gcs-lost"
