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
               damping, the 45 deg capture limit, the cross-track integrator, the loiter law
               and ArduPlane's turn anticipation (the next leg within turn_distance).
``npfg``       Nonlinear path following guidance (Stastny & Siegwart, "On flying backwards",
               2018; PX4 src/lib/npfg): a bearing field from the normalised track error, the
               wind triangle solved for the air-velocity reference, bearing feasibility, the
               excess-wind mitigation (turn into the wind rather than run away), curvature
               feed-forward ramped in near the track, the period bounds.

Every law returns the lateral acceleration the *bank* produces, a = g tan(phi) (the air-mass
relative one); :func:`companion.core.guidance.bank_command` turns it into a bank. ``lqr``
divides its ground-frame demand by cos(course - heading) (the crab), since a bank gives the
ground track only a_ground = g tan(phi) cos(course - heading); ``npfg`` works in the air frame
already; ``l1``, ``linear`` and ``lqr-paper`` use the ground-frame demand as is, as ArduPilot and
the paper do. Laws that want the wind read it from the error (PathError.wind_*; 0: none).

The linear model behind the LQR (paper eq. 6-11): ys' = V_ys, V_ys' = -u, u the acceleration
toward the path, so the commanded right-positive acceleration is a = -u (+ feed-forward).

One implementation, two evaluations: every law and helper takes ``xp``
(:mod:`companion.core.xp`): floats with ``SCALAR`` in flight, numpy arrays of runs with
``NUMPY`` in the batched campaigns (companion.sim.batch). Data-dependent choices are
``xp.where`` (both sides evaluated and guarded), so the text is the same for both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from companion.core.path import PathError
from companion.core.xp import SCALAR, Ops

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

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        ...


def lqr_gains(q1: float, q2: float, r0: float, xp: Ops = SCALAR) -> tuple[float, float]:
    """Gains (k_y, k_v) of u* = k_y ys + k_v V_ys for A = [[0,1],[0,0]], B = [0,-1]^T,
    Q = diag(q1^2, q2^2), R = r0: the Riccati solution p12 = q1 sqrt(r0),
    p22 = sqrt(r0) sqrt(q2^2 + 2 sqrt(r0) q1), u* = (p12 ys + p22 V_ys) / r0 (notes; paper
    eq. 14, which is right)."""
    sr = xp.sqrt(r0)
    return q1 / sr, xp.sqrt(q2 * q2 + 2.0 * sr * q1) / sr


def paper_gains(q1: float, q2: float, r0: float, xp: Ops = SCALAR) -> tuple[float, float]:
    """The gains as the paper's eq. 15 last line prints them (slip 1):
    u* = (1/r0)(q1 ys + sqrt(q2^2 + 2 r0 q1) V_ys). Kept on purpose for ``lqr-paper``."""
    return q1 / r0, xp.sqrt(xp.maximum(q2 * q2 + 2.0 * r0 * q1, 0.0)) / r0


def adaptive_q1(ys_m: float, d_b_m: float, q1_max: float, xp: Ops = SCALAR) -> float:
    """q1 = d_b / (d_b - |ys|), saturated at q1_max (reached at |ys| = d_b (1 - 1/q1_max)) and
    held there outside the band: the corrected eq. 17 (notes, slip 3). Range [1, q1_max]."""
    gap = d_b_m - abs(ys_m)
    floor = d_b_m / q1_max
    return d_b_m / xp.where(gap > floor, gap, floor)


def paper_q1(ys_m: float, d_b_m: float, q1_max: float, xp: Ops = SCALAR) -> float:
    """Eq. 17 as printed, q1 = d_b / (d_b - ys) with the *signed* ys (asymmetric: weaker to the
    left of the path). Where the formula is undefined or negative (ys >= d_b) it is held at
    q1_max, the least change that keeps the law finite."""
    gap = d_b_m - ys_m
    held = gap <= d_b_m / q1_max
    return xp.where(held, q1_max, d_b_m / xp.where(held, 1.0, gap))


def _wrap(a: float, xp: Ops = SCALAR) -> float:
    """An angle wrapped to [-pi, pi) (a half turn, pi, comes back as -pi: a tie in every use)."""
    return a - 2.0 * math.pi * xp.floor((a + math.pi) / (2.0 * math.pi))


def bounded_feedback(
    err: PathError, k_y: float, k_v: float, capture_angle_rad: float, capture_accel_m_s2: float,
    approach_m_s: float | None = None, air_turn: tuple[float, float] | None = None,
    xp: Ops = SCALAR, turn_radius_m: float | None = None, drift_m_rad: float = 0.0,
) -> tuple[float, float]:
    """(ys, V_ys) as fed to a PD-type law, bounded for large errors (notes, slip 4).

    The law u = k_y ys + k_v V_ys settles on the line V_ys = -c ys, c = k_y / k_v. Feeding it
    ys_eff = sign(ys) Vs(|ys|) / c instead makes it settle on the approach speed
    Vs = min(c |ys|, V_cap, sqrt(2 a |ys|)): the LQR's own line near the path, a capture
    speed V_cap far from it (V_g sin(capture angle) by default, a 45 deg course as L1's
    capture limit; ``approach_m_s`` when the caller gives one, e.g. wind-aware), and between
    them the braking curve along which the approach can be taken off with a constant lateral
    acceleration a = capture_accel, well inside the bank limit, so the join does not saturate
    into an overshoot. ys_eff = ys wherever |ys| <= 2 a / c^2.

    When the course error exceeds 90 deg the linear model's V_ys = V_g sin(e) falls back
    toward 0 and would let the law circle; V_ys is then held so that the demand is -/+k_v V_g
    (a full turn) heading the short way round to the capture course (path course -/+ the
    capture angle, toward the path): flying the wrong way 300 m outside an orbit it turns
    toward the orbit, not away.
    With ``air_turn`` = (heading - path course, capture angle in the air) the short way is
    judged on the nose, not the ground course: in a strong wind the ground course lags the
    nose and the air capture angle is steeper than the ground one. With ``turn_radius_m``
    the way round is chosen by where the turn ends (:func:`_turn_round_right`).
    """
    vg = err.ground_speed_m_s
    ys = err.ys_m
    vs = vg * xp.sin(capture_angle_rad) if approach_m_s is None else approach_m_s
    pos = (k_y > 0.0) & (k_v > 0.0)
    c = xp.where(pos, k_y / xp.where(pos, k_v, 1.0), 1.0)
    mag = xp.abs(ys)
    brake = xp.sqrt(2.0 * capture_accel_m_s2 * mag)
    vs_b = xp.where(brake < vs, brake, vs)
    bound = xp.where(ys >= 0.0, vs_b / c, -vs_b / c)
    ys_b = xp.where(vs_b < c * mag, bound, ys)
    ys = xp.where(pos, ys_b, ys)
    vs = xp.where(pos, vs_b, vs)
    # the V_ys model holds while turning toward the path raises V_ys: for the nose within
    # 90 deg of the path course (V_ys = V_a sin(heading error) + wind), in still air the course
    e = err.course_error_rad if air_turn is None else air_turn[0]
    inside = (e >= -_HALF_PI) & (e <= _HALF_PI)
    if xp.all(inside):
        return ys, err.v_ys_m_s
    if air_turn is not None:
        e, gamma = air_turn
    else:
        moving = vg > 0.0
        ratio = xp.minimum(vs / xp.where(moving, vg, 1.0), 1.0)
        gamma = xp.where(moving, xp.asin(xp.maximum(ratio, -1.0)), capture_angle_rad)
    turn_right = _turn_round_right(err.ys_m, e, gamma, turn_radius_m, drift_m_rad, xp)
    # the full turn demand k_v V_g whatever ys_eff holds: V_ys offset by c |ys_eff|
    kv_pos = k_v > 0.0
    hold = vg + xp.where(kv_pos, k_y / xp.where(kv_pos, k_v, 1.0) * abs(ys), 0.0)
    return ys, xp.where(inside, err.v_ys_m_s, xp.where(turn_right, -hold, hold))


def _turn_round_right(ys_m: float, e: float, gamma: float, turn_radius_m: float | None,
                      drift_m_rad: float, xp: Ops = SCALAR) -> bool:
    """Which way :func:`bounded_feedback` turns round (True: right), heading error e beyond
    90 deg, capture angle gamma. Without a turn radius: the short way to the capture course.

    With ``turn_radius_m`` = r the direction is chosen by where the turn ends: the turn
    toward the path (through the heading straight at it: right for ys > 0) is a circle
    whose centre lies |ys| + r cos(e) from the path (cos e < 0 here), moved further from it
    by the wind over the turn, ``drift_m_rad`` per radian the nose has still to swing onto
    the path course (toward it, to e = 0 mod 2 pi); it joins without crossing the path only if
    that is at least r. Otherwise, unless already closing on the path, the vehicle turns
    away until it is (the centre of the toward-turn moves out as it does), then toward: the
    least excursion that joins without an overshoot (a jog, not L1's full loop the other
    way). With the centre 2 r or more from the path, the short way. Each choice holds along
    its own turn (the centre stays put on the toward-turn and moves out on the away-turn),
    so it does not chatter."""
    target = xp.where(ys_m >= 0.0, -gamma, gamma)
    short_right = _wrap(target - e, xp) > 0.0
    if turn_radius_m is None:
        return short_right
    right = ys_m >= 0.0
    rest = _wrap(xp.where(right, -e, e) - math.pi, xp) + math.pi
    centre = abs(ys_m) + turn_radius_m * xp.cos(e) + drift_m_rad * rest
    # closing on the path (heading at least 3 deg toward it): turning away would only bring
    # the toward-turn's centre nearer first
    s_e = xp.sin(e)
    closing = xp.where(right, s_e < -0.05, s_e > 0.05)
    near = (centre >= turn_radius_m) & (centre < 2.0 * turn_radius_m)
    return xp.where(closing | near, right,
                    xp.where(centre >= turn_radius_m, short_right, ys_m < 0.0))


def curvature_feedforward(err: PathError, frame: bool = False,
                          xp: Ops = SCALAR) -> float:
    """a_ff = kappa V_g^2 cos(e), the centripetal acceleration the path needs (0 when flying
    away from the path direction); + right. frame: use the curvature of the concentric
    circle through the vehicle, kappa / (1 - kappa ys) (NPFG's path-frame curvature), held
    within [0.5, 2] times kappa: with it the linear model ys'' = -u holds off an orbit too."""
    k = err.curvature_1_m
    if xp.all(k == 0.0):
        return 0.0
    c = xp.cos(err.course_error_rad)
    if frame:
        f = 1.0 - k * err.ys_m
        k = k / xp.where(f > 2.0, 2.0, xp.where(f < 0.5, 0.5, f))
    ff = xp.where(c <= 0.0, 0.0, k * err.ground_speed_m_s**2 * c)
    return xp.where(err.curvature_1_m == 0.0, 0.0, ff)


class AirData(NamedTuple):
    """The wind triangle at the vehicle: air velocity (NED m/s, ground minus wind), airspeed,
    wind speed, crab = course - heading (rad), and the wind component toward the path (m/s,
    along the normal from the vehicle to the path; negative when it blows away from it)."""

    air_n_m_s: float
    air_e_m_s: float
    airspeed_m_s: float
    wind_m_s: float
    crab_rad: float
    wind_toward_m_s: float


def air_data(err: PathError, xp: Ops = SCALAR) -> AirData:
    course = err.path_course_rad + err.course_error_rad
    vg = err.ground_speed_m_s
    wn, we = err.wind_n_m_s, err.wind_e_m_s
    an, ae = vg * xp.cos(course) - wn, vg * xp.sin(course) - we
    va = xp.hypot(an, ae)
    crab = xp.where((va > 1e-6) & (vg > 1e-6), _wrap(course - xp.atan2(ae, an), xp), 0.0)
    # the right normal of the path is (-sin chi_p, cos chi_p); toward the path is -sign(ys) n
    w_right = -wn * xp.sin(err.path_course_rad) + we * xp.cos(err.path_course_rad)
    return AirData(an, ae, va, xp.hypot(wn, we), crab,
                   xp.where(err.ys_m >= 0, -w_right, w_right))


def into_wind_accel(air: AirData, wind_n_m_s: float, wind_e_m_s: float,
                    gain_1_s: float = 0.5, xp: Ops = SCALAR) -> float:
    """Lateral acceleration (+ right) turning the nose into the wind: a = k V_a (psi_w - psi),
    the heading error wrapped, k in 1/s. Pointing into the wind makes the downwind drift the
    smallest it can be, W - V_a."""
    psi = xp.atan2(air.air_e_m_s, air.air_n_m_s)
    psi_w = xp.atan2(-wind_e_m_s, -wind_n_m_s)
    return gain_1_s * air.airspeed_m_s * _wrap(psi_w - psi, xp)


def ground_speed_along(course_rad: float, airspeed_m_s: float, wind_n_m_s: float,
                       wind_e_m_s: float, xp: Ops = SCALAR) -> tuple[float, float]:
    """(V_g, cos(crab)) of a vehicle holding the ground course ``course_rad`` at the
    airspeed in the wind (NED, blowing toward): the wind triangle, V_g = w_t +
    sqrt(V_a^2 - w_c^2) with w_t, w_c the wind along and across the course, and
    cos(crab) = sqrt(V_a^2 - w_c^2) / V_a. Where the cross wind reaches the airspeed the root
    is taken as 0 (the course cannot be held)."""
    c, s = xp.cos(course_rad), xp.sin(course_rad)
    w_t = wind_n_m_s * c + wind_e_m_s * s
    w_c = -wind_n_m_s * s + wind_e_m_s * c
    along = xp.sqrt(xp.maximum(airspeed_m_s * airspeed_m_s - w_c * w_c, 0.0))
    return w_t + along, along / xp.maximum(airspeed_m_s, 1e-6)


def circle_need_accel(curvature_1_m: float, course_rad: float, airspeed_m_s: float,
                      wind_n_m_s: float, wind_e_m_s: float, xp: Ops = SCALAR) -> float:
    """The air-frame lateral acceleration g tan(phi) (m/s^2, >= 0) that holds a ground track
    of curvature ``curvature_1_m`` on the ground course ``course_rad``: a_ground =
    |kappa| V_g^2 = g tan(phi) cos(crab) (notes; :func:`ground_speed_along`), the cosine
    floored at 0.3 as the crab-aware bank does."""
    vg, cos_crab = ground_speed_along(course_rad, airspeed_m_s, wind_n_m_s, wind_e_m_s, xp)
    return abs(curvature_1_m) * vg * vg / xp.maximum(cos_crab, 0.3)


@dataclass(frozen=True, slots=True)
class LqrLaw:
    """Adaptive-optimal LQR, correctly derived. d_b_m: allowed error band (m); r0: control
    weight R0; q2: V_ys weight; q1_max: saturation of q1; capture_angle_rad: intercept bound;
    capture_accel_m_s2: lateral acceleration budgeted for joining the path from the capture
    course (by default half of what the bank limit allows, set by the config loader);
    accel_limit_m_s2: what the bank limit allows, g tan(phi_max); feedforward: curvature
    feed-forward on orbits and turn arcs; integral_gain_1_s3 and integral_limit_m_s2: the
    bounded bank trim (memory, m/s^2 of lateral acceleration, + right), built only within
    half the band of the path while |V_ys| < 0.15 m/s (a standing error, not a capture), and
    reset by
    :func:`companion.core.guidance.guidance_update` on every leg change; wind_aware: use the
    wind estimate in the error for the capture speed, the crab and excess wind.

    Beyond the paper (all off in ``lqr-paper``):
    - capture speed from the wind triangle: V_cap = V_a sin(capture) + min(w_toward, 0),
      never below min(V_a sin(capture), 0.999 (V_a + w_toward)), so a cross wind blowing away
      from the path cannot stall the approach (the capture heading steepens toward 90 deg in
      the air), and one blowing toward it does not hurry the join into an overshoot;
    - the braking budget shrinks to what the bank limit leaves beside the feed-forward, so a
      small orbit is joined from inside without saturating into an overshoot;
    - crab-aware bank: the demand is scaled by the larger of 1 / cos(course - heading) (the
      crab; a = g tan(phi) cos(course - heading) on the path) and cos(course - path course)
      / cos(heading - path course), the wind's change of the V_ys gain off the path (each
      cosine floored at 0.3); both are 1 in still air;
    - far from the path the approach speed may rise to that of far_capture_angle_rad (70
      deg), but never beyond 0.999 (V_a + w_toward); the braking curve brings it back to the
      45-deg one before the join;
    - steeper than the capture course the still-air gain cos(course - path course) of the
      model is held at cos(capture angle): from square to the path the turn starts at once;
    - turning round (nose more than 90 deg off the path course) the way that ends on the
      path without crossing it, judged on the air turn radius V_a^2 / (0.8 g tan(phi_max))
      and the wind's drift over the turn (:func:`_turn_round_right`): 100 m off a line
      flying the opposite way at 26 m/s it jogs out and joins, rather than cross by 97 m;
    - excess wind (wind >= airspeed): the nose is held into the wind, drifting W - V_a.
    """

    d_b_m: float = 10.0
    r0: float = 10.0
    q2: float = 2.0
    q1_max: float = 2.0
    capture_angle_rad: float = math.radians(45.0)
    capture_accel_m_s2: float = 3.4
    accel_limit_m_s2: float = 6.87
    feedforward: bool = True
    integral_gain_1_s3: float = 0.05
    integral_limit_m_s2: float = 0.86
    wind_aware: bool = True
    far_capture_angle_rad: float = math.radians(70.0)
    brake_feedforward: float = 1.0
    name: str = "lqr"
    turns: str = "fillet"

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        air = air_data(err, xp) if self.wind_aware else None
        q1 = adaptive_q1(err.ys_m, self.d_b_m, self.q1_max, xp)
        k_y, k_v = lqr_gains(q1, self.q2, self.r0, xp)
        ff = curvature_feedforward(err, True, xp) if self.feedforward else 0.0
        if self.feedforward and air is not None and not xp.all(err.curvature_1_m == 0.0):
            ff = ff * self._need_lead(err, air, xp)
        brake, approach, air_turn = self._capture(err, air, ff, xp)
        r_turn, drift = self._turn_round(err, air, xp)
        ys, v_ys = bounded_feedback(err, k_y, k_v, self.capture_angle_rad, brake, approach,
                                    air_turn, xp, r_turn, drift)
        a = -(k_y * ys + k_v * v_ys) + ff + memory
        a = a + self._brake_feedforward(err, k_y / k_v, brake, approach, xp)
        lim = self.integral_limit_m_s2
        learn = ((self.integral_gain_1_s3 > 0.0) & (abs(err.ys_m) < 0.5 * self.d_b_m)
                 & (abs(err.v_ys_m_s) < _TRIM_VYS_M_S))
        trim = xp.where(learn, xp.minimum(xp.maximum(
            memory - self.integral_gain_1_s3 * err.ys_m * dt_s, -lim), lim), memory)
        if air is None or air_turn is None:
            return LawOutput(a, trim, q1)
        # V_ys' = g tan(phi) cos(heading - path course); in still air cos(course - path
        # course), the plant the law was tuned on. Undo the wind's change of that gain:
        # on the path the ratio is 1 / cos(course - heading), the crab (a = g tan(phi)
        # cos(course - heading)); in still air it is 1. Off the path the larger of that
        # and 1 / cos(crab): never less drive than the crab alone asks for
        c_air = xp.cos(air_turn[0])
        c_gnd = xp.cos(err.course_error_rad)
        # steeper than the capture course the still-air gain cos(e) falls toward 0 (turning
        # from square to the path barely slows the approach at first): hold it at the
        # capture course's, so the turn is as hard as the linear law means it to be
        c_cap = math.cos(self.capture_angle_rad)
        ratio = xp.maximum(c_gnd, c_cap) / xp.maximum(c_air, 0.3)
        crab = 1.0 / xp.maximum(xp.cos(air.crab_rad), 0.3)
        a = a * xp.maximum(ratio, crab)
        if self.feedforward and not xp.all(err.curvature_1_m == 0.0):
            a = self._prebank(err, air, a, xp)
        # excess wind (wind >= airspeed): the nose into the wind, no trim
        excess = (air.wind_m_s >= air.airspeed_m_s) & (air.airspeed_m_s > 0.0)
        if not xp.any(excess):
            return LawOutput(a, trim, q1)
        into = into_wind_accel(air, err.wind_n_m_s, err.wind_e_m_s, xp=xp)
        return LawOutput(xp.where(excess, into, a), xp.where(excess, 0.0, trim), q1)

    def _need_lead(self, err: PathError, air: AirData, xp: Ops = SCALAR) -> float:
        """How much the circle's need grows over the next NEED_LEAD_S (the bank's lag): the
        ratio of :func:`circle_need_accel` at the path course reached then to its value
        here, both from the wind triangle (1 in still air, on legs and where the need is
        0), applied in full while |V_ys| is 0 and not at all from _LEAD_VYS_M_S. Fed
        forward, the bank meets a downwind need that rises as the ground speed does,
        instead of lagging it."""
        k = err.curvature_1_m
        va, wn, we = air.airspeed_m_s, err.wind_n_m_s, err.wind_e_m_s
        chi = err.path_course_rad
        here = circle_need_accel(k, chi, va, wn, we, xp)
        ahead = circle_need_accel(k, chi + k * err.ground_speed_m_s * NEED_LEAD_S, va, wn, we,
                                  xp)
        ok = here > 1e-9
        ratio = xp.where(ok, ahead / xp.where(ok, here, 1.0), 1.0)
        # on the path only, faded out as |V_ys| reaches _LEAD_VYS_M_S: a capture's join
        # keeps the feed-forward it was tuned with (S3's overshoot)
        share = xp.maximum(1.0 - abs(err.v_ys_m_s) / _LEAD_VYS_M_S, 0.0)
        return 1.0 + (ratio - 1.0) * share

    def _prebank(self, err: PathError, air: AirData, a: float, xp: Ops = SCALAR) -> float:
        """Anticipate a circle's downwind side that needs more than the bank limit: within
        PREBANK_S of ground travel of the part where :func:`circle_need_accel` exceeds
        g tan(phi_max) (or in it), fly the limit the circle's way, never less than the law
        asks. Starting the limited turn early puts the vehicle inside the circle first, so
        the unavoidable drift out on the downwind side starts from there. At the limit the
        ground track is a trochoid (a circle of V_a / omega drifting with the wind); flown
        from the tangent point where the need reaches the limit it strays 66 m outside a
        150 m orbit at 26 m/s in 12 m/s of wind, started 1.5 s (3.3 s) of flight earlier
        64 m (61 m) after a 1 m (12 m) dip inside: the dip is an overshoot to the inside, so
        the lead stays short. Only on the path: within the band d_b and the capture angle
        of its course (a capture keeps its own law)."""
        k = err.curvature_1_m
        va, wn, we = air.airspeed_m_s, err.wind_n_m_s, err.wind_e_m_s
        chi = err.path_course_rad
        sweep = k * err.ground_speed_m_s * PREBANK_S  # the path course's change ahead
        lim = self.accel_limit_m_s2
        need = xp.maximum(circle_need_accel(k, chi, va, wn, we, xp),
                          circle_need_accel(k, chi + sweep, va, wn, we, xp))
        # the downwind course, where the need peaks, inside the window ahead
        off = _wrap(xp.atan2(we, wn) - chi, xp) * xp.where(k > 0.0, 1.0, -1.0)
        peak = abs(k) * (va + air.wind_m_s) ** 2
        need = xp.where((off >= 0.0) & (off <= abs(sweep)) & (air.wind_m_s > 0.0),
                        xp.maximum(need, peak), need)
        near = ((abs(err.ys_m) < self.d_b_m) & (abs(err.course_error_rad) < self.capture_angle_rad)
                & (k != 0.0))
        on = near & (need > lim)
        turn = xp.where(k > 0.0, xp.maximum(a, lim), xp.minimum(a, -lim))
        return xp.where(on, turn, a)

    def _turn_round(self, err: PathError, air: AirData | None, xp: Ops = SCALAR
                    ) -> tuple[float, float]:
        """(r, drift per radian) judging which way to turn round (:func:`bounded_feedback`):
        the air turn radius V_a^2 / (0.8 g tan(phi_max)), and how far the wind carries the
        turn away from the path per radian the nose swings, -w_toward r / V_a."""
        if air is None:
            vg = err.ground_speed_m_s
            return vg * vg / (_TURN_SHARE * self.accel_limit_m_s2), 0.0
        va = air.airspeed_m_s
        r = va * va / (_TURN_SHARE * self.accel_limit_m_s2)
        return r, -air.wind_toward_m_s * r / xp.maximum(va, 1.0)

    def _brake_feedforward(self, err: PathError, c: float, brake: float,
                           approach: float | None, xp: Ops = SCALAR) -> float:
        """On the braking curve V = sqrt(2 a |ys|) the approach must slow at a; the V_ys loop
        alone would lag it by a / k_v and arrive too fast. Feed the deceleration forward
        (+ away from the path side) while the curve is the limit and the vehicle closes
        faster than the 45-deg capture speed (the far approach; nearer in, the lag is what
        the paper's scenarios were tuned with)."""
        base = err.ground_speed_m_s * math.sin(self.capture_angle_rad)
        closing = xp.where(err.ys_m > 0.0, -err.v_ys_m_s, err.v_ys_m_s)
        if self.brake_feedforward <= 0.0 or xp.all(closing <= base):
            return 0.0  # (what the test below gives then)
        mag = abs(err.ys_m)
        v_brake = xp.sqrt(2.0 * brake * mag)
        cap = base if approach is None else approach
        off = ((self.brake_feedforward <= 0.0) | (mag <= 0.0) | (v_brake >= cap)
               | (v_brake >= c * mag) | (closing <= base)
               | (abs(err.course_error_rad) > _HALF_PI))
        return xp.where(off, 0.0,
                        self.brake_feedforward * xp.where(err.ys_m > 0.0, brake, -brake))

    def _capture(self, err: PathError, air: AirData | None, ff: float,
                 xp: Ops = SCALAR) -> tuple[float, float | None, tuple[float, float] | None]:
        """(braking acceleration, approach speed cap, (heading - path course, air capture
        angle)) for :func:`bounded_feedback`."""
        brake = self.capture_accel_m_s2
        spare = _BRAKE_SHARE * self.accel_limit_m_s2 - abs(ff)
        low = 0.25 * self.capture_accel_m_s2
        # what the bank limit leaves beside the feed-forward
        brake = xp.where(spare < brake, xp.maximum(spare, low), brake)
        if air is None:
            return brake, None, None
        va, w_to = air.airspeed_m_s, air.wind_toward_m_s
        base = va * math.sin(self.capture_angle_rad)
        floor = _SQUARE_SHARE * (va + w_to)
        approach = xp.maximum(base + xp.minimum(w_to, 0.0), xp.minimum(base, floor))
        flying = va > 0.0
        va_s = xp.where(flying, va, 1.0)
        sin_air = xp.where(flying, (approach - w_to) / va_s, 1.0)
        gamma_air = xp.asin(xp.minimum(xp.maximum(sin_air, 0.0), 1.0))
        # on the capture heading a bank moves V_ys only by g tan(phi) cos(gamma_air): brake
        # no harder than that allows
        brake = xp.maximum(xp.minimum(brake, 0.7 * self.accel_limit_m_s2 * xp.cos(gamma_air)),
                           low)
        # far from the path a steeper course closes faster: a second braking curve, at what
        # a bank does on that steeper heading, takes the speed back to the 45-deg one by the
        # distance where the first curve begins
        # heading - path course = course error - crab (crab = course - heading)
        turn = (_wrap(err.course_error_rad - air.crab_rad, xp), gamma_air)
        beyond = abs(err.ys_m) - approach * approach / (2.0 * brake)
        if not xp.any(beyond > 0.0):
            return brake, approach, turn
        far = xp.minimum(va * math.sin(self.far_capture_angle_rad) + xp.minimum(w_to, 0.0),
                         xp.maximum(floor, approach))
        sin_far = xp.where(flying, xp.minimum(xp.maximum((far - w_to) / va_s, 0.0), 1.0), 1.0)
        brake_far = xp.maximum(0.7 * self.accel_limit_m_s2 * xp.sqrt(1.0 - sin_far * sin_far),
                               low)
        steeper = xp.minimum(far, xp.sqrt(approach * approach
                                          + 2.0 * brake_far * xp.maximum(beyond, 0.0)))
        approach = xp.where((far > approach) & (beyond > 0.0), steeper, approach)
        return brake, approach, turn


NEED_LEAD_S = 0.3  # s: the circle's need fed forward this far ahead: a first-order roll loop
# lags a ramp by its time constant plus its delay: 0.3 s, the simulator's default roll loop
# (the fits to ArduPlane's and PX4's SITL: 0.12 + 0.04 s and 0.2 + 0.05 s, before the
# telemetry and guidance steps)
PREBANK_S = 1.5  # s of ground travel ahead of an over-limit downwind side the limit is flown
# (LqrLaw._prebank: longer leads stray less outside and dip more inside)
_SQUARE_SHARE = 0.999  # of the closing speed square to the path (V_a + w_toward) a capture may use
_TURN_SHARE = 0.8  # of g tan(bank limit): the turn that judges which way to turn round
_BRAKE_SHARE = 0.65  # of g tan(bank limit): braking plus feed-forward stay within it
_LEAD_VYS_M_S = 0.25  # the need's lead fades out by this |V_ys| (joining, not tracking)
_TRIM_VYS_M_S = 0.15  # the trim learns only in quasi-steady flight, not while converging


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
    turns: str = "fillet"

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        q1 = paper_q1(err.ys_m, self.d_b_m, self.q1_max, xp)
        k_y, k_v = paper_gains(q1, self.q2, self.r0, xp)
        ys, v_ys = bounded_feedback(err, k_y, k_v, self.capture_angle_rad, self.capture_accel_m_s2,
                                    xp=xp)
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
    turns: str = "fillet"

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        k_v = 2.0 * self.damping * xp.sqrt(self.k_y)
        ys, v_ys = bounded_feedback(
            err, self.k_y, k_v, self.capture_angle_rad, self.capture_accel_m_s2, xp=xp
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
    wp_radius_m: float = 90.0
    name: str = "l1"
    turns: str = "switch"

    def switch_distance_m(self, ground_speed_m_s: float, xp: Ops = SCALAR) -> float:
        """ArduPlane's turn anticipation for a 90 deg (or larger) turn:
        AP_L1_Control::turn_distance(wp_radius) = min(WP_RADIUS, L1 distance), the L1
        distance zeta T V_g / pi; verify_nav_wp scales it by the turn angle below 90 deg
        (done in :func:`companion.core.path.track_mission`). WP_RADIUS defaults to 90 m."""
        l1 = self.damping * self.period_s * xp.maximum(ground_speed_m_s, 0.1) / math.pi
        return xp.minimum(self.wp_radius_m, l1)

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        vg = xp.maximum(err.ground_speed_m_s, 0.1)
        e = err.course_error_rad
        v_t = vg * xp.cos(e)
        v_n = vg * xp.sin(e)
        k_l1 = 4.0 * self.damping * self.damping
        loiter = err.curvature_1_m != 0.0
        acc_loiter = self._loiter(err, vg, v_t, v_n, k_l1, xp)
        l1 = xp.maximum(self.damping * self.period_s * vg / math.pi, 0.1)
        dist_a = err.start_dist_m
        along = err.along_track_m
        to_start = (dist_a > l1) & (along / xp.maximum(dist_a, 1.0) < -0.7071)
        # To the leg start: Nu is the angle from velocity to the bearing to A, in the leg's
        # (along, right) axes where ArduPilot's a % b is a_t b_n - a_n b_t.
        nu_a = xp.atan2(v_t * -err.ys_m - v_n * -along, v_t * -along + v_n * -err.ys_m)
        nu2 = xp.atan2(-v_n, v_t)
        sin_nu1 = xp.minimum(xp.maximum(-err.ys_m / l1, -0.7071), 0.7071)
        nu1 = xp.asin(sin_nu1)
        grown = xp.where(abs(nu1) < math.radians(5.0), xp.minimum(xp.maximum(
            memory + nu1 * self.xtrack_i_gain * dt_s, -0.1), 0.1), memory)
        integ = xp.where(self.xtrack_i_gain <= 0.0, 0.0, grown)
        nu = xp.where(to_start, nu_a, nu1 + integ + nu2)
        integ = xp.where(to_start, memory, integ)
        nu = xp.minimum(xp.maximum(nu, -_HALF_PI), _HALF_PI)
        acc = k_l1 * vg * vg / l1 * xp.sin(nu)
        return LawOutput(xp.where(loiter, acc_loiter, acc), xp.where(loiter, 0.0, integ),
                         math.nan)

    def _loiter(self, err: PathError, vg: float, v_t: float, v_n: float, k_l1: float,
                xp: Ops = SCALAR) -> float:
        kappa = xp.where(err.curvature_1_m != 0.0, err.curvature_1_m, 1.0)  # 0: not a loiter
        radius = 1.0 / abs(kappa)
        direction = xp.where(kappa > 0.0, 1.0, -1.0)  # ArduPilot: +1 clockwise
        omega = 2.0 * math.pi / self.period_s
        kx = omega * omega
        kv = 2.0 * self.damping * omega
        l1 = self.damping * self.period_s * xp.maximum(vg, 1.0) / math.pi
        xtrack_circ = err.start_dist_m - radius
        radial_out_vel = -direction * v_n
        xtrack_vel_cap = direction * v_t
        ltrack_vel_cap = -radial_out_vel
        nu = xp.minimum(xp.maximum(xp.atan2(xtrack_vel_cap, ltrack_vel_cap), -_HALF_PI),
                        _HALF_PI)
        acc_cap = k_l1 * vg * vg / l1 * xp.sin(nu)
        pd = xtrack_circ * kx + radial_out_vel * kv
        vel_tangent = xtrack_vel_cap * direction
        pd = xp.where((ltrack_vel_cap < 0.0) & (vel_tangent < 0.0), xp.maximum(pd, 0.0), pd)
        ctr = vel_tangent * vel_tangent / xp.maximum(0.5 * radius, radius + xtrack_circ)
        acc_circ = direction * (pd + ctr)
        capture = (xtrack_circ > 0.0) & (direction * acc_cap < direction * acc_circ)
        return xp.where(capture, acc_cap, acc_circ)


_NPFG_MIN_RADIUS_M = 0.5


class NpfgGeometry(NamedTuple):
    """The bearing field at the vehicle: unit bearing (NED), look-ahead angle (rad), track
    proximity sin^2(look-ahead) in [0, 1], the track-error bound (m)."""

    bearing_n: float
    bearing_e: float
    look_ahead_rad: float
    proximity: float
    bound_m: float


def npfg_bearing(ys_m: float, path_course_rad: float, ground_speed_m_s: float,
                 time_const_s: float, xp: Ops = SCALAR) -> NpfgGeometry:
    """Stastny & Siegwart's bearing field: the track-error bound e_b = V_g T (T = period x
    damping; for V_g < 1 m/s the bound 0.5 T (V_g^2 + 1), to stay away from 0), the
    normalised error e_n = min(|ys| / e_b, 1), the look-ahead angle (pi/2)(e_n - 1)^2 from
    the direction straight to the path toward the path tangent."""
    vg = ground_speed_m_s
    bound = xp.where(vg > 1.0, vg * time_const_s, 0.5 * time_const_s * (vg * vg + 1.0))
    en = xp.minimum(abs(ys_m) / bound, 1.0)
    lam = _HALF_PI * (en - 1.0) ** 2
    tn, te = xp.cos(path_course_rad), xp.sin(path_course_rad)
    s = xp.where(ys_m >= 0.0, 1.0, -1.0)  # to the path: -sign(ys) x the right normal (-te, tn)
    cl, sl = xp.cos(lam), xp.sin(lam)
    bn = cl * (s * te) + sl * tn
    be = cl * (-s * tn) + sl * te
    return NpfgGeometry(bn, be, lam, sl * sl, bound)


def bearing_feasibility(wind_cross_m_s: float, wind_dot_m_s: float, airspeed_m_s: float,
                        wind_m_s: float, buffer_m_s: float, xp: Ops = SCALAR) -> float:
    """How feasible a bearing is, 0..1: sin^2((pi/2) clip((V_a - w_x) / buffer, 0, 1)) with
    w_x the wind across the bearing, or the whole wind speed when it has a component against
    the bearing (the paper's continuous feasibility function)."""
    wx = xp.where(wind_dot_m_s < 0.0, wind_m_s, abs(wind_cross_m_s))
    x = xp.minimum(xp.maximum((airspeed_m_s - wx) / buffer_m_s, 0.0), 1.0)
    s = xp.sin(_HALF_PI * x)
    return s * s


def npfg_air_reference(bn: float, be: float, wn: float, we: float, airspeed_m_s: float,
                       wind_m_s: float, xp: Ops = SCALAR) -> tuple[float, float]:
    """The air-velocity reference (NED m/s) that makes the ground velocity lie along the
    bearing: the wind triangle with the airspeed's along-bearing part sqrt(V_a^2 - w_x^2)
    and its cross part cancelling the wind's. Where no airspeed can hold the bearing (wind
    across it at or above V_a, or wind >= V_a with a component against it), the mitigation:
    the direction of sqrt(W^2 - V_a^2) b - w, which points into the wind, leaning toward the
    bearing, so the vehicle drifts back as slowly as it can instead of running away."""
    w_cross = wn * be - we * bn  # cross2D(wind, bearing), + when the wind pushes left
    w_dot = wn * bn + we * be
    ok = (abs(w_cross) < airspeed_m_s) & ((w_dot > 0.0) | (wind_m_s < airspeed_m_s))
    along = xp.sqrt(xp.maximum(airspeed_m_s * airspeed_m_s - w_cross * w_cross, 0.0))
    # along the bearing plus w_cross along its right normal (-be, bn)
    on_n, on_e = along * bn - w_cross * be, w_cross * bn + along * be
    k = xp.sqrt(xp.maximum(wind_m_s * wind_m_s - airspeed_m_s * airspeed_m_s, 0.0))
    rn, re = k * bn - wn, k * be - we
    norm = xp.hypot(rn, re)
    tiny = norm < 1e-9
    norm = xp.where(tiny, 1.0, norm)
    off_n = xp.where(tiny, -wn, rn / norm * airspeed_m_s)
    off_e = xp.where(tiny, -we, re / norm * airspeed_m_s)
    return xp.where(ok, on_n, off_n), xp.where(ok, on_e, off_e)


@dataclass(frozen=True, slots=True)
class NpfgLaw:
    """Nonlinear path following guidance with excess-wind handling, written from Stastny &
    Siegwart (2018) and PX4's documentation of src/lib/npfg. period_s, damping: NPFG_PERIOD
    (10 s) and NPFG_DAMPING (0.7); roll_tau_s: NPFG_ROLL_TC (0.5 s) for the period's lower
    bound pi tau / zeta (x NPFG_PERIOD_SF 1.5); airspeed_buffer_m_s: the feasibility buffer.

    a = k_p (v_a x v_ref) / |v_ref| (+-k_p V_a beyond 90 deg of heading error),
    k_p = 4 pi zeta / T, plus feasibility x proximity x the curvature feed-forward
    V_a (1 + w_t / sqrt(V_a^2 - w_n^2)) kappa' max(V_g . t, 0), kappa' the curvature at the
    vehicle's distance from an orbit's centre. The result is an air-relative acceleration
    (bank = atan(a / g)). Left out: airspeed increments (min ground speed, track keeping):
    the companion commands bank only. Turns: the mission's fillet arcs.
    """

    period_s: float = 10.0
    damping: float = 0.7
    roll_tau_s: float = 0.5
    period_safety: float = 1.5
    airspeed_buffer_m_s: float = 1.5
    name: str = "npfg"
    turns: str = "fillet"

    def step(self, err: PathError, memory: float, dt_s: float, xp: Ops = SCALAR) -> LawOutput:
        air = air_data(err, xp)
        va = xp.maximum(air.airspeed_m_s, 0.1)
        wn, we, w = err.wind_n_m_s, err.wind_e_m_s, air.wind_m_s
        period = xp.maximum(self.period_s,
                            self.period_safety * math.pi * self.roll_tau_s / self.damping)
        k_p = 4.0 * math.pi * self.damping / period
        g = npfg_bearing(err.ys_m, err.path_course_rad, err.ground_speed_m_s,
                         period * self.damping, xp)
        tn, te = xp.cos(err.path_course_rad), xp.sin(err.path_course_rad)
        buf = self.airspeed_buffer_m_s
        feas_track = bearing_feasibility(wn * te - we * tn, wn * tn + we * te, va, w, buf, xp)
        feas = bearing_feasibility(wn * g.bearing_e - we * g.bearing_n,
                                   wn * g.bearing_n + we * g.bearing_e, va, w, buf, xp)
        rn, re = npfg_air_reference(g.bearing_n, g.bearing_e, wn, we, va, w, xp)
        dot = air.air_n_m_s * rn + air.air_e_m_s * re
        cross = air.air_n_m_s * re - air.air_e_m_s * rn
        a = xp.where(dot < 0.0, k_p * xp.where(cross >= 0.0, va, -va),
                     k_p * cross / xp.maximum(xp.hypot(rn, re), 1e-6))
        kappa = err.curvature_1_m
        kappa_here = kappa / xp.maximum(1.0 - kappa * err.ys_m, abs(kappa) * _NPFG_MIN_RADIUS_M)
        course = err.path_course_rad + err.course_error_rad
        v_t = err.ground_speed_m_s * xp.cos(course - err.path_course_rad)
        w_cross = wn * te - we * tn
        w_dot = wn * tn + we * te
        ratio = 1.0 + w_dot / xp.maximum(xp.sqrt(xp.maximum(va * va - w_cross * w_cross, 0.0)),
                                         1e-6)
        ff = feas * feas_track * g.proximity * va * ratio * kappa_here * xp.maximum(v_t, 0.0)
        return LawOutput(xp.where(kappa != 0.0, a + ff, a), 0.0, math.nan)


LAW_NAMES = ("lqr", "lqr-paper", "linear", "l1", "npfg")

