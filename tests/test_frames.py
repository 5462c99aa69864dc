"""fleet.frames: the plain-float conversions of the per-message paths give the very values of
the array ones."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fleet import frames

ANGLES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20.0, 20.0),
    st.sampled_from([0.0, -0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, 2 * math.pi]),
)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))


@given(ANGLES)
def test_a_yaw_as_a_float_is_the_array_yaw(yaw_ned_rad: float) -> None:
    with np.errstate(invalid="ignore"):
        expected = float(frames.yaw_ned_to_map(yaw_ned_rad))
    assert _same(frames.yaw_ned_to_map_float(yaw_ned_rad), expected)
    with np.errstate(invalid="ignore"):
        expected = float(frames.yaw_map_to_ned(yaw_ned_rad))
    assert _same(frames.yaw_map_to_ned_float(yaw_ned_rad), expected)


@given(st.tuples(*(st.floats(allow_nan=False, allow_infinity=False) for _ in range(3))))
def test_a_vector_as_floats_is_the_array_vector(ned: tuple[float, float, float]) -> None:
    as_floats = frames.ned_to_map_xyz(*ned)
    assert as_floats == tuple(frames.ned_to_map(np.array(ned)).tolist())
    assert frames.map_to_ned_xyz(*as_floats) == ned
