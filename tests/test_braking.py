"""The gcs's check of every vehicle's braking (WPNAV_ACCEL) against the separation's."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from gcs.braking import BRAKING_PARAM, braking_report, braking_warnings


def test_a_fleet_that_brakes_as_counted_on_is_ok_and_says_nothing() -> None:
    report = braking_report(5.0, {1: 500.0, 2: 500.0, 3: 800.0})
    assert report["ok"] and report["checked"] == 3
    assert report["under"] == {} and report["unknown"] == []
    assert braking_warnings(report) == []


def test_soft_and_silent_vehicles_are_named() -> None:
    report = braking_report(5.0, {1: 500.0, 2: 250.0, 3: None, 4: 499.0})
    assert not report["ok"]
    assert report["under"] == {2: 2.5, 4: 4.99}
    assert report["unknown"] == [3]
    under, unknown = braking_warnings(report)
    assert "2 vehicle(s) brake softer" in under and "agents 2, 4" in under and BRAKING_PARAM in under
    assert "brake_m_s2 5" in under and "not guaranteed" in under
    assert "did not report" in unknown and "agents 3" in unknown


@given(
    st.floats(0.1, 20.0),
    st.dictionaries(st.integers(1, 2000), st.one_of(st.none(), st.floats(0.0, 3000.0)), max_size=60),
)
def test_every_vehicle_is_ok_under_or_unknown_and_only_one_of_them(brake: float, accel: dict) -> None:
    report = braking_report(brake, accel)
    under, unknown = set(report["under"]), set(report["unknown"])
    assert not under & unknown
    for agent, value in accel.items():
        if value is None:
            assert agent in unknown
        elif value / 100.0 < brake - 1e-9:
            assert agent in under and report["under"][agent] == round(value / 100.0, 3)
        else:
            assert agent not in under | unknown
    assert report["checked"] == len(accel) - len(unknown)
    assert report["ok"] == (not under and not unknown)
    assert len(braking_warnings(report)) == bool(under) + bool(unknown)
