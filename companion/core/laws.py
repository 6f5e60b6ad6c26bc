"""Lateral guidance laws (pure): each maps a :class:`~companion.core.path.PathError` to a lateral
acceleration, positive to the right (m/s^2). Sign conventions: see :mod:`companion.core.path`.

Laws
----
``lqr``        The adaptive-optimal LQR of the seed paper with the gains derived correctly
               (guidance notes, "The LQR gains, derived correctly"), q1 adapted from |ys| and
               saturated, curvature feed-forward on orbits and a bounded intercept.
``lqr-paper``  The paper's formulas *as printed* (eq. 15 last line, eq. 17 with the signed ys),
               no feed-forward: a faithful reproduction, slips included (notes, slips 1, 3, 5).
``linear``     The paper's linear law: PD on ys and V_ys, u = K_y ys + K_v V_ys, which is the
               linearisation of L1 (a ~ w^2 y + 2 zeta w y').
``l1``         The nonlinear L1 law (Park, Deyst & How 2004) in ArduPilot's form
               (libraries/AP_L1_Control: update_waypoint and update_loiter), with period,
               damping, the 45 deg capture limit, the cross-track integrator and the loiter law.

The linear model behind the LQR (paper eq. 6-11): ys' = V_ys, V_ys' = -u, u the acceleration
toward the path, so the commanded right-positive acceleration is a = -u (+ feed-forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from companion.core.path import PathError

_HALF_PI = 0.5 * math.pi


class LawOutput(NamedTuple):
    """accel_m_s2: lateral acceleration demand, + right. memory: the law's internal state
    (the L1 cross-track integrator, rad), handed back on the next call. q1: the LQR weight in
    force (nan for the other laws)."""

    accel_m_s2: float
    memory: float
    q1: float


class Law(Protocol):
    @property
    def name(self) -> str: ...

    def step(self, err: PathError, memory: float, dt_s: float) -> LawOutput: ...


def lqr_gains(q1: float, q2: float, r0: float) -> tuple[float, float]:
    """Gains (k_y, k_v) of u* = k_y ys + k_v V_ys for A = [[0,1],[0,0]], B = [0,-1]^T,
    Q = diag(q1^2, q2^2), R = r0: the Riccati solution p12 = q1 sqrt(r0),
    p22 = sqrt(r0) sqrt(q2^2 + 2 sqrt(r0) q1), u* = (p12 ys + p22 V_ys) / r0 (notes; paper
    eq. 14, which is right)."""
    sr = math.sqrt(r0)
    return q1 / sr, math.sqrt(q2 * q2 + 2.0 * sr * q1) / sr


def paper_gains(q1: float, q2: float, r0: float) -> tuple[float, float]:
    """The gains as the paper's eq. 15 last line prints them (slip 1):
    u* = (1/r0)(q1 ys + sqrt(q2^2 + 2 r0 q1) V_ys). Kept on purpose for ``lqr-paper``."""
    return q1 / r0, math.sqrt(max(q2 * q2 + 2.0 * r0 * q1, 0.0)) / r0


def adaptive_q1(ys_m: float, d_b_m: float, q1_max: float) -> float:
    """q1 = d_b / (d_b - |ys|), saturated at q1_max (reached at |ys| = d_b (1 - 1/q1_max)) and
    held there outside the band: the corrected eq. 17 (notes, slip 3). Range [1, q1_max]."""
    gap = d_b_m - abs(ys_m)
    floor = d_b_m / q1_max
    return d_b_m / (gap if gap > floor else floor)


def paper_q1(ys_m: float, d_b_m: float, q1_max: float) -> float:
    """Eq. 17 as printed, q1 = d_b / (d_b - ys) with the *signed* ys (asymmetric: weaker to the
    left of the path). Where the formula is undefined or negative (ys >= d_b) it is held at
    q1_max, the least change that keeps the law finite."""
    gap = d_b_m - ys_m
    if gap <= d_b_m / q1_max:
        return q1_max
    return d_b_m / gap


def bounded_feedback(
    err: PathError, k_y: float, k_v: float, capture_angle_rad: float, capture_accel_m_s2: float
) -> tuple[float, float]:
    """(ys, V_ys) as fed to a PD-type law, bounded for large errors (notes, slip 4).

    The law u = k_y ys + k_v V_ys settles on the line V_ys = -c ys, c = k_y / k_v. Feeding it
    ys_eff = sign(ys) Vs(|ys|) / c instead makes it settle on the approach speed
    Vs = min(c |ys|, V_g sin(capture angle), sqrt(2 a |ys|)): the LQR's own line near the
    path, a capture course of at most 45 deg (as L1's capture limit) far from it, and between
    them the braking curve along which the approach can be taken off with a constant lateral
    acceleration a = capture_accel, well inside the bank limit, so the join does not saturate
    into an overshoot. ys_eff = ys wherever |ys| <= 2 a / c^2.

    When the course error exceeds 90 deg the linear model's V_ys = V_g sin(e) falls back
    toward 0 and would let the law circle; V_ys is then held at +/-V_g so the turn always heads
    for the capture course.
    """
    vg = err.ground_speed_m_s
    ys = err.ys_m
    if k_y > 0.0 and k_v > 0.0:
        c = k_y / k_v
        mag = ys if ys >= 0.0 else -ys
        vs = vg * math.sin(capture_angle_rad)
        brake = math.sqrt(2.0 * capture_accel_m_s2 * mag)
        if brake < vs:
            vs = brake
        if vs < c * mag:
            ys = vs / c if ys >= 0.0 else -vs / c
    e = err.course_error_rad
    if e > _HALF_PI:
        return ys, vg
    if e < -_HALF_PI:
        return ys, -vg
    return ys, err.v_ys_m_s


def curvature_feedforward(err: PathError) -> float:
    """a_ff = kappa V_g^2 cos(e), the centripetal acceleration the path needs (0 when flying
    away from the path direction); + right."""
    if err.curvature_1_m == 0.0:
        return 0.0
    c = math.cos(err.course_error_rad)
    return err.curvature_1_m * err.ground_speed_m_s**2 * c if c > 0.0 else 0.0


@dataclass(frozen=True, slots=True)
class LqrLaw:
    """Adaptive-optimal LQR, correctly derived. d_b_m: allowed error band (m); r0: control
    weight R0; q2: V_ys weight; q1_max: saturation of q1; capture_angle_rad: intercept bound;
    capture_accel_m_s2: lateral acceleration budgeted for joining the path from the capture
    course (by default half of what the bank limit allows, set by the config loader);
    feedforward: curvature feed-forward on orbits."""

    d_b_m: float = 10.0
    r0: float = 10.0
    q2: float = 2.0
    q1_max: float = 2.0
    capture_angle_rad: float = math.radians(45.0)
    capture_accel_m_s2: float = 3.4
    feedforward: bool = True
    name: str = "lqr"

    def step(self, err: PathError, memory: float, dt_s: float) -> LawOutput:
        q1 = adaptive_q1(err.ys_m, self.d_b_m, self.q1_max)
        k_y, k_v = lqr_gains(q1, self.q2, self.r0)
        ys, v_ys = bounded_feedback(err, k_y, k_v, self.capture_angle_rad, self.capture_accel_m_s2)
        a = -(k_y * ys + k_v * v_ys)
        if self.feedforward:
            a += curvature_feedforward(err)
        return LawOutput(a, 0.0, q1)


@dataclass(frozen=True, slots=True)
class PaperLqrLaw:
    """The paper's LQR exactly as printed (eq. 15 last line, eq. 17 signed), no feed-forward.
    LABELLED FAITHFUL REPRODUCTION: it carries the paper's slips on purpose. q2 = 1 as eq. 17
    prints it; q1_max only guards the region where eq. 17 is undefined. The intercept bound
    stays on so the paper's own 50 m-off starts can be flown at all."""

    d_b_m: float = 10.0
    r0: float = 10.0
    q2: float = 1.0
    q1_max: float = 10.0
    capture_angle_rad: float = math.radians(45.0)
    capture_accel_m_s2: float = 3.4
    name: str = "lqr-paper"

    def step(self, err: PathError, memory: float, dt_s: float) -> LawOutput:
        q1 = paper_q1(err.ys_m, self.d_b_m, self.q1_max)
        k_y, k_v = paper_gains(q1, self.q2, self.r0)
        ys, v_ys = bounded_feedback(err, k_y, k_v, self.capture_angle_rad, self.capture_accel_m_s2)
        return LawOutput(-(k_y * ys + k_v * v_ys), 0.0, q1)


@dataclass(frozen=True, slots=True)
class LinearLaw:
    """The paper's linear law, u = K_y ys + K_v V_ys with K_v = 2 zeta sqrt(K_y); the defaults
    are the linearised L1 at ArduPilot's period (omega = 2 pi / 17 s) with critical damping."""

    k_y: float = (2.0 * math.pi / 17.0) ** 2
    damping: float = 1.0
    capture_angle_rad: float = math.radians(45.0)
    capture_accel_m_s2: float = 3.4
    name: str = "linear"

    def step(self, err: PathError, memory: float, dt_s: float) -> LawOutput:
        k_v = 2.0 * self.damping * math.sqrt(self.k_y)
        ys, v_ys = bounded_feedback(
            err, self.k_y, k_v, self.capture_angle_rad, self.capture_accel_m_s2
        )
        return LawOutput(-(self.k_y * ys + k_v * v_ys), 0.0, math.nan)


@dataclass(frozen=True, slots=True)
class L1Law:
    """ArduPilot's L1 controller (AP_L1_Control). period_s: NAVL1_PERIOD (17 s); damping:
    NAVL1_DAMPING (0.75); xtrack_i_gain: NAVL1_XTRACK_I (0.02). memory: the integrator (rad).

    Waypoint law: L1 = zeta T V_g / pi, a = 4 zeta^2 V_g^2 / L1 sin(Nu), Nu = Nu1 + Nu2,
    sin(Nu1) = xtrack / L1 limited to +/-0.7071 (45 deg capture), Nu2 the velocity angle to the
    leg; behind a +/-135 deg arc of the leg start and further than L1 from it, it flies to the
    start. Loiter law: a = Kx (d - R) + Kv d' + V_t^2 / max(R/2, d), Kx = w^2, Kv = 2 zeta w,
    switching from the capture law where the two cross. ArduPilot's "prevent indecision" and
    its "passed B by 3 s" branch are left out: missions here switch legs at the end plane.
    """

    period_s: float = 17.0
    damping: float = 0.75
    xtrack_i_gain: float = 0.02
    name: str = "l1"

    def step(self, err: PathError, memory: float, dt_s: float) -> LawOutput:
        vg = max(err.ground_speed_m_s, 0.1)
        e = err.course_error_rad
        v_t = vg * math.cos(e)
        v_n = vg * math.sin(e)
        k_l1 = 4.0 * self.damping * self.damping
        if err.curvature_1_m != 0.0:
            return LawOutput(self._loiter(err, vg, v_t, v_n, k_l1), 0.0, math.nan)
        l1 = max(self.damping * self.period_s * vg / math.pi, 0.1)
        dist_a = err.start_dist_m
        along = err.along_track_m
        integ = memory
        if dist_a > l1 and along / max(dist_a, 1.0) < -0.7071:
            # To the leg start: Nu is the angle from velocity to the bearing to A, in the leg's
            # (along, right) axes where ArduPilot's a % b is a_t b_n - a_n b_t.
            nu = math.atan2(v_t * -err.ys_m - v_n * -along, v_t * -along + v_n * -err.ys_m)
        else:
            nu2 = math.atan2(-v_n, v_t)
            sin_nu1 = min(max(-err.ys_m / l1, -0.7071), 0.7071)
            nu1 = math.asin(sin_nu1)
            if self.xtrack_i_gain <= 0.0:
                integ = 0.0
            elif abs(nu1) < math.radians(5.0):
                integ = min(max(integ + nu1 * self.xtrack_i_gain * dt_s, -0.1), 0.1)
            nu = nu1 + integ + nu2
        nu = min(max(nu, -_HALF_PI), _HALF_PI)
        return LawOutput(k_l1 * vg * vg / l1 * math.sin(nu), integ, math.nan)

    def _loiter(self, err: PathError, vg: float, v_t: float, v_n: float, k_l1: float) -> float:
        radius = 1.0 / abs(err.curvature_1_m)
        direction = 1.0 if err.curvature_1_m > 0.0 else -1.0  # ArduPilot: +1 clockwise
        omega = 2.0 * math.pi / self.period_s
        kx = omega * omega
        kv = 2.0 * self.damping * omega
        l1 = self.damping * self.period_s * max(vg, 1.0) / math.pi
        xtrack_circ = err.start_dist_m - radius
        radial_out_vel = -direction * v_n
        xtrack_vel_cap = direction * v_t
        ltrack_vel_cap = -radial_out_vel
        nu = min(max(math.atan2(xtrack_vel_cap, ltrack_vel_cap), -_HALF_PI), _HALF_PI)
        acc_cap = k_l1 * vg * vg / l1 * math.sin(nu)
        pd = xtrack_circ * kx + radial_out_vel * kv
        vel_tangent = xtrack_vel_cap * direction
        if ltrack_vel_cap < 0.0 and vel_tangent < 0.0:
            pd = max(pd, 0.0)
        ctr = vel_tangent * vel_tangent / max(0.5 * radius, radius + xtrack_circ)
        acc_circ = direction * (pd + ctr)
        if xtrack_circ > 0.0 and direction * acc_cap < direction * acc_circ:
            return acc_cap
        return acc_circ


LAW_NAMES = ("lqr", "lqr-paper", "linear", "l1")

