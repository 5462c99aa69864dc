"""Tracking gains: pole placement, the Hurwitz check, and the exact discretization."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from covernet.errors import GainError
from covernet.gains import Gains, check_hurwitz, closed_loop_matrices, discretize, gains_from_poles


def test_quadruple_pole() -> None:
    g = gains_from_poles([-2.0] * 4)
    np.testing.assert_allclose(g.as_array(), [8.0, 24.0, 32.0, 16.0], rtol=1e-12)
    np.testing.assert_allclose(np.sort_complex(g.poles()), [-2.0] * 4, atol=1e-3)  # a 4-fold root


@pytest.mark.parametrize(
    "poles",
    [
        [-1 + 2j, -1 - 2j, -3.0, -4.0],
        [-0.5 + 1j, -0.5 - 1j, -2 + 0.5j, -2 - 0.5j],
        [-1.0, -2.0, -3.0, -4.0],
        np.array([-2.5 + 0j] * 4),
    ],
)
def test_pole_placement_round_trip(poles: list) -> None:
    g = gains_from_poles(poles)
    assert all(isinstance(v, float) for v in (g.k1, g.k2, g.k3, g.k4))
    np.testing.assert_allclose(np.sort_complex(g.poles()), np.sort_complex(np.asarray(poles)), atol=1e-3)
    # the characteristic polynomial vanishes at every requested pole
    for p in poles:
        assert abs(np.polyval([1.0, *g.as_array()], p)) < 1e-9 * max(1.0, abs(p) ** 4)
    # and the closed-loop matrix has those eigenvalues
    a, _ = closed_loop_matrices(g)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(a)), np.sort_complex(np.asarray(poles)), atol=1e-3
    )


def test_distinct_poles_give_known_gains() -> None:
    # (s+1)(s+2)(s+3)(s+4) = s^4 + 10 s^3 + 35 s^2 + 50 s + 24
    np.testing.assert_allclose(gains_from_poles([-1, -2, -3, -4]).as_array(), [10, 35, 50, 24])
    # (s^2 + 2s + 5)(s + 1)^2 = s^4 + 4 s^3 + 10 s^2 + 12 s + 5
    np.testing.assert_allclose(gains_from_poles([-1 + 2j, -1 - 2j, -1, -1]).as_array(), [4, 10, 12, 5])


@pytest.mark.parametrize(
    "poles,match",
    [
        ([-1 + 1j, -1 + 1j, -2.0, -3.0], "conjugate"),
        ([-1 + 1j, -2.0, -3.0, -4.0], "conjugate"),
        ([1.0, -2.0, -3.0, -4.0], "negative real"),
        ([0.0, -2.0, -3.0, -4.0], "negative real"),
        ([1j, -1j, -3.0, -4.0], "negative real"),
        ([0.5 + 1j, 0.5 - 1j, -3.0, -4.0], "negative real"),
        ([-1.0, -2.0, -3.0], "four"),
        ([-1.0] * 5, "four"),
        ([-1.0, -2.0, float("nan"), -3.0], "four"),
        ([-1.0, -2.0, float("-inf"), -3.0], "four"),
    ],
)
def test_bad_poles(poles: list, match: str) -> None:
    with pytest.raises(GainError, match=match):
        gains_from_poles(poles)


@pytest.mark.parametrize(
    "k",
    [
        (1.0, 1.0, 1.0, 1.0),  # k1 k2 = k3
        (0.0, 1.0, 1.0, 1.0),
        (8.0, 24.0, 32.0, -16.0),
        (1.0, 10.0, 1.0, 10.0),  # k1 k2 k3 = 10 <= k3^2 + k1^2 k4 = 11
        (float("nan"), 1.0, 1.0, 1.0),
        (float("inf"), 24.0, 32.0, 16.0),
    ],
)
def test_non_hurwitz_gains_raise(k: tuple) -> None:
    with pytest.raises(GainError):
        Gains(*k)


def test_check_hurwitz_needs_four_gains() -> None:
    with pytest.raises(GainError, match="four"):
        check_hurwitz(np.array([8.0, 24.0, 32.0]))
    check_hurwitz(np.array([8.0, 24.0, 32.0, 16.0]))


@settings(max_examples=200, deadline=None)
@given(k=st.tuples(*[st.floats(-5.0, 60.0, allow_nan=False)] * 4))
def test_hurwitz_check_agrees_with_the_roots(k: tuple) -> None:
    roots = np.roots([1.0, *k])
    margin = roots.real.max()
    if abs(margin) < 1e-3 * max(1.0, np.abs(roots).max()):
        return  # too close to the imaginary axis for the roots to decide
    if margin < 0:
        check_hurwitz(np.array(k))
        assert Gains(*k).as_array().tolist() == list(k)
    else:
        with pytest.raises(GainError):
            check_hurwitz(np.array(k))


@settings(max_examples=50, deadline=None)
@given(
    re=st.lists(st.floats(-6.0, -0.2), min_size=2, max_size=2),
    im=st.lists(st.floats(0.0, 5.0), min_size=2, max_size=2),
)
def test_any_left_half_plane_poles_are_accepted(re: list, im: list) -> None:
    poles = [re[0] + 1j * im[0], re[0] - 1j * im[0], re[1] + 1j * im[1], re[1] - 1j * im[1]]
    g = gains_from_poles(poles)
    assert (g.poles().real < 0).all()


def _integrate(gains: Gains, x0: np.ndarray, r_d: float, t_s: float) -> np.ndarray:
    a, b = closed_loop_matrices(gains)
    sol = solve_ivp(lambda _t, x: a @ x + b * r_d, (0.0, t_s), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize("poles", [[-2.0] * 4, [-3.5] * 4, [-1 + 2j, -1 - 2j, -3.0, -4.0]])
@pytest.mark.parametrize("dt", [0.05, 0.01, 0.5])
def test_discretize_matches_the_continuous_loop(poles: list, dt: float) -> None:
    g = gains_from_poles(poles)
    ad, bd = discretize(g, dt)
    assert ad.shape == (4, 4) and bd.shape == (4,)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x0 = rng.normal(size=4) * [10, 3, 1, 0.5]
        r_d = float(rng.normal() * 20)
        np.testing.assert_allclose(ad @ x0 + bd * r_d, _integrate(g, x0, r_d, dt), atol=1e-9, rtol=1e-9)


def test_discretize_over_many_steps_matches_a_long_integration() -> None:
    g = gains_from_poles([-2.5] * 4)
    ad, bd = discretize(g, 0.05)
    x = np.array([1.0, -2.0, 0.5, 0.0])
    for _ in range(40):  # 2 s
        x = ad @ x + bd * 7.0
    np.testing.assert_allclose(x, _integrate(g, np.array([1.0, -2.0, 0.5, 0.0]), 7.0, 2.0), atol=1e-8)


@pytest.mark.parametrize("poles", [[-2.0] * 4, [-2.5] * 4, [-0.8 + 0.6j, -0.8 - 0.6j, -1.5, -2.0]])
def test_step_response_converges(poles: list) -> None:
    ad, bd = discretize(gains_from_poles(poles), 0.05)
    x = np.zeros(4)
    for _ in range(int(40 / 0.05)):
        x = ad @ x + bd * 3.0
    np.testing.assert_allclose(x, [3.0, 0, 0, 0], atol=1e-6)
    # the equilibrium is exactly the setpoint at rest
    np.testing.assert_allclose(ad @ [3.0, 0, 0, 0] + bd * 3.0, [3.0, 0, 0, 0], atol=1e-12)
    # and the discrete loop is stable
    assert np.abs(np.linalg.eigvals(ad)).max() < 1.0


def test_discrete_poles_are_exp_of_continuous_poles() -> None:
    g = gains_from_poles([-1.0, -2.0, -3.0, -4.0])
    ad, _ = discretize(g, 0.1)
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(ad).real), np.sort(np.exp(-0.1 * np.arange(1, 5))), rtol=1e-9
    )


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan")])
def test_discretize_rejects_bad_steps(dt: float) -> None:
    with pytest.raises(ValueError):
        discretize(gains_from_poles([-2.0] * 4), dt)


@pytest.mark.parametrize(
    "k", [(1e200, 1e200, 1e200, 1e200), (1e160, 1e160, 1.0, 1.0), (1e160, 1.0, 1.0, 1e100)]
)
def test_gains_too_large_to_check_are_refused_without_a_warning(k: tuple) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning: overflow
        with pytest.raises(GainError, match="too large to check"):
            check_hurwitz(np.array(k))
