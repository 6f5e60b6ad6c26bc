import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_are

from companion.config.settings import build_law
from companion.core.errors import InputError
from companion.core.guidance import BankLimits, bank_command, guidance_update
from companion.core.laws import (
    L1Law,
    LinearLaw,
    LqrLaw,
    PaperLqrLaw,
    adaptive_q1,
    lqr_gains,
    paper_gains,
    paper_q1,
)
from companion.core.path import Line, Mission, Orbit, PathError

A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [-1.0]])


@pytest.mark.parametrize("q1", np.logspace(-1, 2, 13))
@pytest.mark.parametrize("r0", np.logspace(-1, 2, 13))
@pytest.mark.parametrize("q2", [0.0, 1.0, 2.0, 5.0])
def test_lqr_gains_match_riccati(q1: float, r0: float, q2: float) -> None:
    P = solve_continuous_are(A, B, np.diag([q1 * q1, q2 * q2]), np.array([[r0]]))
    K = (1.0 / r0) * B.T @ P  # u* = -K x; with B = [0, -1]: u* = (p12 ys + p22 V_ys) / r0
    k_y, k_v = lqr_gains(q1, q2, r0)
    assert k_y == pytest.approx(-K[0, 0], rel=1e-9)
    assert k_v == pytest.approx(-K[0, 1], rel=1e-9)


def test_paper_gains_carry_the_printed_slip() -> None:
    # Eq. 15 last line: 1/R0 instead of 1/sqrt(R0), and 2 R0 q1 under the root.
    k_y, k_v = paper_gains(2.0, 1.0, 10.0)
    assert k_y == pytest.approx(0.2)
    assert k_v == pytest.approx(math.sqrt(41.0) / 10.0)
    assert (k_y, k_v) != pytest.approx(lqr_gains(2.0, 1.0, 10.0))
    assert lqr_gains(2.0, 1.0, 1.0) == pytest.approx(paper_gains(2.0, 1.0, 1.0))


def test_adaptive_q1_is_symmetric_bounded_and_saturates() -> None:
    assert adaptive_q1(0.0, 10.0, 2.0) == 1.0
    assert adaptive_q1(3.0, 10.0, 5.0) == adaptive_q1(-3.0, 10.0, 5.0) == pytest.approx(10 / 7)
    assert adaptive_q1(500.0, 10.0, 5.0) == 5.0
    assert adaptive_q1(10.0, 10.0, 5.0) == 5.0  # eq. 17 is singular here; ours is not
    ys = np.linspace(0, 30, 301)
    q = [adaptive_q1(y, 10.0, 5.0) for y in ys]
    assert all(b >= a for a, b in zip(q, q[1:], strict=False))


def test_paper_q1_is_the_signed_formula_and_asymmetric() -> None:
    assert paper_q1(5.0, 10.0, 10.0) == pytest.approx(2.0)
    assert paper_q1(-5.0, 10.0, 10.0) == pytest.approx(10 / 15)
    assert paper_q1(10.0, 10.0, 10.0) == 10.0  # undefined as printed: held at the guard
    assert paper_q1(50.0, 10.0, 10.0) == 10.0  # negative as printed


def _err(ys: float, v_ys: float = 0.0, vg: float = 25.0, curv: float = 0.0) -> PathError:
    e = math.asin(max(-1.0, min(1.0, v_ys / vg))) if vg > 0 else 0.0
    return PathError(ys, v_ys, 0.0, e, curv, vg, 0.0, abs(ys), 0)


def test_lqr_steers_toward_the_path() -> None:
    law = LqrLaw()
    assert law.step(_err(5.0), 0.0, 0.02).accel_m_s2 < 0  # right of path -> accelerate left
    assert law.step(_err(-5.0), 0.0, 0.02).accel_m_s2 > 0
    assert law.step(_err(0.0, 3.0), 0.0, 0.02).accel_m_s2 < 0  # drifting right -> left


def test_lqr_small_error_is_exactly_the_riccati_law() -> None:
    law = LqrLaw(d_b_m=10.0, r0=10.0, q2=2.0, q1_max=2.0, feedforward=False)
    q1 = adaptive_q1(1.0, 10.0, 2.0)
    k_y, k_v = lqr_gains(q1, 2.0, 10.0)
    out = law.step(_err(1.0, -0.5), 0.0, 0.02)
    assert out.accel_m_s2 == pytest.approx(-(k_y * 1.0 + k_v * -0.5))
    assert out.q1 == pytest.approx(q1)


def test_feedforward_supplies_the_centripetal_acceleration() -> None:
    on_clockwise = _err(0.0, 0.0, 25.0, 1.0 / 600.0)
    a = LqrLaw().step(on_clockwise, 0.0, 0.02).accel_m_s2
    assert a == pytest.approx(25.0**2 / 600.0)
    assert PaperLqrLaw().step(on_clockwise, 0.0, 0.02).accel_m_s2 == 0.0


def test_intercept_is_bounded_far_from_the_path() -> None:
    law = LqrLaw()
    # 500 m off, already closing at the far capture speed (70 deg, but no faster than 0.99
    # of the square closing speed V_a + w_toward: here 25 sin 70 m/s): no further turn
    # toward the path; on a 45 deg course it still turns toward it (left, from the right)
    vg = 25.0
    v_ys = -vg * math.sin(math.radians(70))
    far = law.step(_err(500.0, v_ys), 0.0, 0.02).accel_m_s2
    assert abs(far) < 1e-9
    v45 = -vg * math.sin(math.radians(45))
    assert law.step(_err(500.0, v45), 0.0, 0.02).accel_m_s2 < -1.0
    # the paper's law keeps the 45 deg bound
    assert abs(PaperLqrLaw().step(_err(500.0, v45), 0.0, 0.02).accel_m_s2) < 1e-9
    # course error 120 deg (away and backward): the short way to the capture course
    # (path course - 45 deg) is left, 165 deg against 195 deg, at full demand
    away = PathError(500.0, vg * math.sin(math.radians(120)), 0.0, math.radians(120), 0.0,
                     vg, 0.0, 500.0, 0)
    assert law.step(away, 0.0, 0.02).accel_m_s2 < -5.0
    # flying the wrong way (170 deg): the short way is right, toward the path (125 deg
    # against 235 deg); the old law turned away from it first
    wrong = PathError(500.0, vg * math.sin(math.radians(170)), 0.0, math.radians(170), 0.0,
                      vg, 0.0, 500.0, 0)
    assert law.step(wrong, 0.0, 0.02).accel_m_s2 > 5.0


def test_l1_matches_ardupilot_on_a_leg() -> None:
    # On the leg's line, flying along it: no demand. 10 m right, parallel: ArduPilot's
    # a = K V^2/L1 sin(Nu1), sin(Nu1) = xtrack / L1 with xtrack = -ys (left positive).
    law = L1Law(period_s=17.0, damping=0.75, xtrack_i_gain=0.0)
    assert law.step(_err(0.0), 0.0, 0.02).accel_m_s2 == pytest.approx(0.0)
    l1 = 0.75 * 17.0 * 25.0 / math.pi
    expected = 4 * 0.75**2 * 25.0**2 / l1 * (-10.0 / l1)
    assert law.step(_err(10.0), 0.0, 0.02).accel_m_s2 == pytest.approx(expected)


def test_l1_loiter_holds_the_circle_with_its_centripetal_term() -> None:
    law = L1Law()
    on = PathError(0.0, 0.0, 0.0, 0.0, -1.0 / 600.0, 25.0, 0.0, 600.0, 0)  # ccw, on the circle
    assert law.step(on, 0.0, 0.02).accel_m_s2 == pytest.approx(-(25.0**2) / 600.0)


def test_l1_integrator_is_bounded() -> None:
    law = L1Law(xtrack_i_gain=0.1)
    mem = 0.0
    for _ in range(100000):
        mem = law.step(_err(1.0), mem, 0.1).memory
    assert abs(mem) <= 0.1


def test_linear_law_is_a_pd_law() -> None:
    law = LinearLaw(k_y=0.2, damping=1.0)
    assert law.step(_err(2.0, 1.0), 0.0, 0.02).accel_m_s2 == pytest.approx(
        -(0.2 * 2.0 + 2.0 * math.sqrt(0.2) * 1.0))


def make_law(name: str):
    return build_law(name, {}, "test", BankLimits())


def test_build_law_rejects_unknown_names_and_takes_parameters() -> None:
    with pytest.raises(InputError):
        make_law("pid")
    law = build_law("l1", {"l1": {"period_s": 20.0}}, "test", BankLimits())
    assert law.name == "l1" and law.period_s == 20.0


def test_bank_command_limits_and_slew() -> None:
    lim = BankLimits(math.radians(30), math.radians(60))
    assert bank_command(1e6, 0.0, 10.0, lim) == pytest.approx(math.radians(30))
    assert bank_command(1e6, 0.0, 0.1, lim) == pytest.approx(math.radians(6))
    assert bank_command(-1e6, 0.0, 0.1, lim) == pytest.approx(-math.radians(6))
    assert bank_command(math.nan, 0.2, 1.0, lim) == 0.0
    assert bank_command(9.80665, 0.0, 10.0, BankLimits(math.radians(50), 0.0)) == pytest.approx(
        math.pi / 4)


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
speed = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)
speed_or_zero = st.one_of(st.just(0.0), speed)
paths = st.one_of(
    st.builds(Line, finite, finite, finite, finite),
    st.builds(lambda n, e: Line(n, e, n, e), finite, finite),  # zero-length leg
    st.builds(Orbit, finite, finite, st.floats(1.0, 1e5), st.booleans()),
)


@given(
    seg=paths,
    n=finite, e=finite, vn=speed_or_zero, ve=speed_or_zero,
    law_name=st.sampled_from(["lqr", "lqr-paper", "linear", "l1"]),
    prev=st.floats(-3.0, 3.0), mem=st.floats(-0.1, 0.1), dt=st.floats(0.0, 1.0),
    at_centre=st.booleans(),
)
def test_bank_is_finite_and_limited_for_any_finite_state(
    seg, n, e, vn, ve, law_name, prev, mem, dt, at_centre
) -> None:
    if at_centre and isinstance(seg, Orbit):
        n, e = seg.centre_n_m, seg.centre_e_m
    limits = BankLimits(math.radians(35), math.radians(60))
    res = guidance_update(Mission((seg,)), 0, n, e, vn, ve, make_law(law_name), mem, prev,
                          dt, limits)
    # the law's own demand: bank_command would turn a NaN into wings level and hide it
    assert math.isfinite(res.accel_m_s2)
    assert math.isfinite(res.bank_cmd_rad)
    assert math.isfinite(res.error.ys_m) and math.isfinite(res.error.v_ys_m_s)
    assert math.isfinite(res.memory)
