"""Issue 12's "must show" items flown offline, each on its own small scenario: turns, wrong-
way starts, a far line in a cross wind, excess wind, infeasible orbits, the bank trim; and the
geometry they rest on (turn arcs, ArduPlane's turn distance, NPFG's bearing field)."""

import math

import numpy as np
import pytest

from companion.app import campaign
from companion.app.cli import main
from companion.core.geo import ARDUPILOT_EARTH_RADIUS_M, LocalFrame
from companion.core.laws import (
    L1Law,
    adaptive_q1,
    bearing_feasibility,
    lqr_gains,
    npfg_air_reference,
    npfg_bearing,
)
from companion.core.path import (
    Line,
    Mission,
    Orbit,
    corner,
    mission_feasibility,
    orbit_bank_need_rad,
    track_mission,
)
from companion.sim.scenario import parse_scenario
from companion.sim.simulate import run_scenario

G = 9.80665
SPEC = campaign.CampaignSpec(
    name="t", settle_band_m=1.0, capture_band_m=2.0,
    base={"rates": {"integration_hz": 50.0, "telemetry_hz": 25.0},
          "guidance": {"bank_limit_deg": 35.0, "bank_slew_deg_s": 60.0, "rate_hz": 25.0}},
    families=(), origin="test")


def fly(law: str, **run):
    p = {"airspeed_m_s": 18.0, "wind_m_s": 0.0, "wind_from_deg": 0.0, "duration_s": 200.0,
         "run": "t", "law": law, **run}
    for k, v in campaign.FAMILY_AXES[p["path"]].items():
        p.setdefault(k, v[0])
    sc = parse_scenario(campaign.scenario_raw(p, SPEC), "test")
    return run_scenario(sc, sc.law(law)), sc


# --- geometry ---------------------------------------------------------------------------

def test_fillet_of_a_right_angle_is_the_closed_form() -> None:
    a, b = Line(0, 0, 1000, 0), Line(1000, 0, 1000, 1000)
    c = corner(a, b, 100.0)
    assert c.angle_rad == pytest.approx(math.pi / 2)  # a right turn
    assert c.tangent_m == pytest.approx(100.0)  # R tan(45 deg)
    assert (c.centre_n_m, c.centre_e_m) == pytest.approx((900.0, 100.0))
    mission = Mission((a, b))
    # on the arc, at its midpoint: on the path, with the arc's curvature, still on leg 0
    mid_n = 900.0 + 100.0 * math.cos(math.radians(45))
    mid_e = 100.0 - 100.0 * math.sin(math.radians(45))
    err = track_mission(mission, 0, mid_n - 0.01, mid_e + 0.01, 1.0, 1.0, 100.0)
    assert abs(err.ys_m) < 0.02 and err.curvature_1_m == pytest.approx(1 / 100.0)
    # past the bisector: leg 1, still on the arc
    err = track_mission(mission, 0, mid_n + 0.5, mid_e + 0.5, 1.0, 1.0, 100.0)
    assert err.leg_index == 1 and abs(err.ys_m) < 0.5


def test_short_legs_shrink_the_fillet_and_the_turn_is_announced() -> None:
    a, b, c = Line(0, 0, 1000, 0), Line(1000, 0, 1000, 40), Line(1000, 40, 0, 40)
    k = corner(a, b, 100.0)
    assert k.tangent_m == pytest.approx(20.0) and k.radius_m == pytest.approx(20.0)
    bad = mission_feasibility(Mission((a, b, c)), 18.0, 0.0, math.radians(35), 100.0)
    assert bad and bad[0].segment == 0 and "20 m arc" in bad[0].reason


def test_l1_switches_at_ardupilots_turn_distance() -> None:
    law = L1Law()
    l1 = 0.75 * 17.0 * 18.0 / math.pi  # 73 m: below WP_RADIUS 90 m
    assert law.switch_distance_m(18.0) == pytest.approx(l1)
    assert law.switch_distance_m(30.0) == 90.0
    m = Mission((Line(0, 0, 1000, 0), Line(1000, 0, 1000 + 1000, 1000)))  # a 45 deg turn
    d = l1 * 45 / 90
    assert track_mission(m, 0, 1000 - d + 0.1, 0, 18, 0, 0.0, l1).leg_index == 1
    assert track_mission(m, 0, 1000 - d - 0.1, 0, 18, 0, 0.0, l1).leg_index == 0


def test_orbit_bank_need_and_feasibility() -> None:
    need = math.degrees(orbit_bank_need_rad(150.0, 26.0, 12.0))
    assert need == pytest.approx(math.degrees(math.atan(38.0**2 / (G * 150.0))))
    orbit = Mission((Orbit(0, 0, 150.0),))
    assert mission_feasibility(orbit, 26.0, 12.0, math.radians(35))
    assert not mission_feasibility(orbit, 26.0, 6.0, math.radians(35))  # 32 deg: flyable
    assert "not below the airspeed" in mission_feasibility(orbit, 18.0, 20.0, 0.6)[0].reason


def test_npfg_bearing_field_and_wind_triangle() -> None:
    # on the path the bearing is the tangent; at or beyond the bound, straight at the path
    on = npfg_bearing(0.0, 0.0, 20.0, 7.0)
    assert (on.bearing_n, on.bearing_e) == pytest.approx((1.0, 0.0))
    far = npfg_bearing(500.0, 0.0, 20.0, 7.0)  # right of a north leg: west, to the path
    assert (far.bearing_n, far.bearing_e) == pytest.approx((0.0, -1.0), abs=1e-12)
    assert far.proximity == pytest.approx(0.0, abs=1e-12)
    # the air reference puts the ground velocity on the bearing
    rn, re = npfg_air_reference(1.0, 0.0, 3.0, -8.0, 18.0, math.hypot(3, 8))
    assert math.hypot(rn, re) == pytest.approx(18.0)
    assert re + -8.0 == pytest.approx(0.0, abs=1e-9) and rn + 3.0 > 0
    # excess wind from the north (blowing south): into the wind, leaning to the bearing
    rn, re = npfg_air_reference(0.0, 1.0, -20.0, 0.0, 18.0, 20.0)
    assert rn > 0.9 * 18.0 and re > 0.0
    assert bearing_feasibility(0.0, -5.0, 18.0, 20.0, 1.5) == 0.0
    assert bearing_feasibility(0.0, 5.0, 18.0, 5.0, 1.5) == 1.0


def test_spherical_geodesy_is_ardupilots_flat_earth() -> None:
    sph = LocalFrame(-35.0, 149.0, 100.0, model="spherical")
    m_per_deg = ARDUPILOT_EARTH_RADIUS_M * math.pi / 180.0
    n, e, d = sph.to_ned(-35.001, 149.001, 90.0)
    assert n == pytest.approx(-0.001 * m_per_deg)
    assert e == pytest.approx(0.001 * m_per_deg * math.cos(math.radians(-35.0005)))
    assert d == pytest.approx(10.0)
    lat, lon, alt = sph.to_geodetic(n, e, d)
    assert (lat, lon, alt) == pytest.approx((-35.001, 149.001, 90.0), abs=1e-9)
    wgs = LocalFrame(-35.0, 149.0, 100.0)
    nw, ew, _ = wgs.to_ned(-35.0054, 149.0, 100.0)  # ~600 m south
    ns, _, _ = sph.to_ned(-35.0054, 149.0, 100.0)
    assert 0.5 < abs(nw - ns) < 5.0  # the two worlds disagree by metres over an orbit
    with pytest.raises(ValueError):
        LocalFrame(0.0, 0.0, model="flat")


# --- flown ------------------------------------------------------------------------------

TURNS = [(v, t, w) for v in (18.0, 26.0) for t in (45.0, 100.0, 135.0) for w in (0.0, 12.0)]


@pytest.mark.parametrize("airspeed, turn, wind", TURNS)
def test_lqr_turns_are_one_smooth_bank(airspeed, turn, wind) -> None:
    """Any turn up to 135 deg at 18-26 m/s: within 3 m of the path (10 m in a 12 m/s cross
    wind) and no full-swing bank reversal."""
    res, sc = fly("lqr", path="mission", shape="turn", turn_deg=turn, turn_side="right",
                  airspeed_m_s=airspeed, wind_m_s=wind, wind_from_deg=270.0, duration_s=150.0)
    ys = res.column("ys_m")
    assert np.max(np.abs(ys)) <= (3.0 if wind == 0.0 else 10.0)
    t, cmd = res.column("t_s"), res.column("bank_cmd_deg")
    assert campaign.bank_reversals(t, cmd, 35.0) == 0
    assert res.column("leg")[-1] == 1  # the turn was flown


@pytest.mark.parametrize("law", ["lqr", "npfg"])
@pytest.mark.parametrize("airspeed, wind", [(18.0, 0.0), (26.0, 0.0), (18.0, 12.0)])
def test_wrong_way_starts_turn_toward_the_path(law, airspeed, wind) -> None:
    """300 m outside an orbit flying the wrong way: max |ys| at most the start offset plus
    1.2 turn radii (the radius at the bank limit and the largest ground speed)."""
    res, _ = fly(law, path="orbit", radius_m=300.0, direction="cw", start_offset_m=300.0,
                 wrong_way=True, airspeed_m_s=airspeed, wind_m_s=wind, wind_from_deg=270.0)
    r_turn = (airspeed + wind) ** 2 / (G * math.tan(math.radians(35)))
    assert np.max(np.abs(res.column("ys_m"))) <= 300.0 + 1.2 * r_turn
    assert res.metrics["settle_time_s"] is not None


def test_far_line_in_a_cross_wind_is_reached_in_200_s() -> None:
    """1 km off a line, 12 m/s blowing away from it, 18 m/s airspeed: on the line (within
    2 m) within 200 s. The fixed 45 deg capture of the old law closed at 0.7 m/s here."""
    res, _ = fly("lqr", path="line", offset_m=1000.0, heading="along", wind_m_s=12.0,
                 wind_from_deg=270.0, duration_s=260.0)
    t, ys = res.column("t_s"), res.column("ys_m")
    on = np.nonzero(np.abs(ys) <= 2.0)[0]
    assert on.size and t[on[0]] <= 200.0
    assert np.max(np.abs(ys[on[0]:])) <= 2.0  # and stays there


def _drift(res) -> tuple[float, float]:
    t = res.column("t_s")
    sel = t >= 100.0
    vn = np.polyfit(t[sel], res.column("north_m")[sel], 1)[0]
    ve = np.polyfit(t[sel], res.column("east_m")[sel], 1)[0]
    return math.hypot(vn, ve), math.degrees(res.rows[-1][0].heading_rad)


@pytest.fixture(scope="module")
def excess():
    """20 m/s from the west on an 18 m/s airframe, a line flown north from 200 m east."""
    return {law: fly(law, path="line", offset_m=200.0, heading="along", wind_m_s=20.0,
                     wind_from_deg=270.0, duration_s=200.0)[0] for law in ("lqr", "npfg", "l1")}


def test_excess_wind_points_into_it_and_drifts_at_the_excess(excess) -> None:
    for law in ("lqr", "npfg"):
        speed, heading = _drift(excess[law])
        assert speed <= 2.0 + 0.05, law
        assert abs(((heading - 270.0) + 180.0) % 360.0 - 180.0) <= 10.0, law
        assert "not below the airspeed" in excess[law].metrics["infeasible"][0]
    # l1 flies its capture course across the wind instead and is carried off faster
    assert _drift(excess["l1"])[0] > _drift(excess["lqr"])[0] + 1.0


def test_bank_trim_removes_a_bank_tracking_error(tmp_path) -> None:
    """A roll loop that settles 2 deg short of every command: the bounded trim takes the
    steady offset away; without it the orbit is flown metres off."""
    raw = {"name": "bias", "duration_s": 240.0,
           "vehicle": {"airspeed_m_s": 22.0, "bank_bias_deg": -2.0},
           "start": {"north_m": 0.0, "east_m": 600.0, "heading_deg": 0.0},
           "path": [{"type": "orbit", "centre_m": [0.0, 0.0], "radius_m": 600.0,
                     "direction": "ccw"}],
           "rates": {"integration_hz": 50.0}, "guidance": {"rate_hz": 25.0}}
    sc = parse_scenario(raw, "t")
    on = run_scenario(sc, sc.law("lqr")).metrics["steady_mean_ys_m"]
    raw["lqr"] = {"integral_gain": 0.0}
    off = run_scenario(parse_scenario(raw, "t"), None).metrics["steady_mean_ys_m"]
    # closed form without the trim: the law must command the 2 deg the loop loses, a
    # lateral-acceleration change g (tan(phi_need + 2) - tan(phi_need)) bought with k_y ys
    # (inside the band, V_ys = 0); the extra bank turns it inside the orbit (ys < 0)
    need = math.atan(22.0**2 / (G * 600.0))
    d_a = G * (math.tan(need) - math.tan(need - math.radians(2.0)))
    k_y, _ = lqr_gains(adaptive_q1(off, 10.0, 2.0), 2.0, 10.0)
    assert off == pytest.approx(-d_a / k_y, rel=0.05)
    assert abs(on) < 0.05 * abs(off)


def test_simulate_announces_an_infeasible_orbit(tmp_path, capsys) -> None:
    spec = tmp_path / "tight.toml"
    spec.write_text(
        'name = "tight"\nduration_s = 20.0\n[vehicle]\nairspeed_m_s = 26.0\n'
        '[wind]\nspeed_m_s = 12.0\n[start]\nnorth_m = 0.0\neast_m = 150.0\n'
        '[[path]]\ntype = "orbit"\ncentre_m = [0.0, 0.0]\nradius_m = 150.0\n')
    assert main(["simulate", str(spec), "--out", str(tmp_path / "o"), "--no-plots",
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "not flyable as drawn" in err and "needs 44 deg" in err


def test_npfg_is_a_law_of_the_commands() -> None:
    from companion.app.cli import build_parser

    for cmd in (["simulate", "x.toml", "--out", "o"], ["run"], ["demo"]):
        assert build_parser().parse_args([*cmd, "--law", "npfg"]).law == "npfg"


def test_geodesy_is_a_run_config_key(tmp_path) -> None:
    from companion.core.errors import InputError
    from companion.shells.runconfig import parse_run_config

    assert parse_run_config({}, "x", {}).companion.geodesy == "wgs84"
    cfg = parse_run_config({"companion": {"geodesy": "spherical"}}, "x", {})
    assert cfg.companion.geodesy == "spherical"
    with pytest.raises(InputError, match="geodesy"):
        parse_run_config({"companion": {"geodesy": "flat"}}, "x", {})
    # `run` keeps the waypoint geometry unless asked; -1: (cruise + 10 m/s)^2 / (0.8 g tan 35)
    assert parse_run_config({}, "x", {}).companion.turn_radius_m == 0.0
    want = (25.0 + 10.0) ** 2 / (0.8 * G * math.tan(math.radians(35.0)))
    auto = parse_run_config({"guidance": {"turn_radius_m": -1.0}}, "x", {})
    assert auto.companion.turn_radius_m == pytest.approx(want)


def test_run_wind_estimate_from_heading_and_airspeed() -> None:
    from companion.core.guidance import BankLimits
    from companion.flight.tracking import WIND_TAU_S, PathTracker

    tr = PathTracker(L1Law(), BankLimits())
    # flying north at 20 m/s air, 5 m/s east wind: ground (20, 5); after many taus the
    # estimate is the wind
    for _ in range(int(20 * WIND_TAU_S / 0.04)):
        tr.observe_wind((20.0, 5.0), 0.0, 20.0, 22.0, 0.04)
    assert tr.wind_ne_m_s == pytest.approx((0.0, 5.0), abs=1e-6)
    # a failed airspeed sensor (0 m/s) cannot invent an excess wind: the estimate decays
    for _ in range(int(20 * WIND_TAU_S / 0.04)):
        tr.observe_wind((20.0, 5.0), 0.0, 0.0, 22.0, 0.04)
    assert math.hypot(*tr.wind_ne_m_s) < 1e-3


def test_run_announces_an_orbit_the_estimated_wind_makes_infeasible() -> None:
    """The tracker reports, once per path and wind step, what the pure core finds: a 150 m
    orbit at 26 m/s is flyable in still air and not in a 12 m/s wind (44 deg needed)."""
    from companion.core.guidance import BankLimits
    from companion.flight.missions import LocalMission
    from companion.flight.tracking import WIND_TAU_S, PathTracker

    lm = LocalMission(Mission((Orbit(0.0, 0.0, 150.0, True),)), (1,), LocalFrame(0.0, 0.0))
    tr = PathTracker(L1Law(), BankLimits(math.radians(35.0)))
    assert tr.infeasible(lm, 1, 26.0) == ()
    for _ in range(int(20 * WIND_TAU_S / 0.04)):  # 26 m/s north, 12 m/s east wind
        tr.observe_wind((26.0, 12.0), 0.0, 26.0, 26.0, 0.04)
    said = tr.infeasible(lm, 1, 26.0)
    assert len(said) == 1 and "needs 44 deg" in said[0]
    assert tr.infeasible(lm, 1, 26.0) == ()  # said once
