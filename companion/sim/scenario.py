"""Scenario files (TOML) for the offline simulator: vehicle, wind, start, path, law, metrics.

See ``configs/scenarios/`` for the paper's scenarios; every key is listed in the schemas below
with its unit in its name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config.schema import Field, Schema, check_keys, load_toml, validate
from companion.config.settings import (
    GUIDANCE_SCHEMA,
    PathLimits,
    build_bank_limits,
    build_law,
    build_mission,
    check_mission_flyable,
)
from companion.core.errors import InputError
from companion.core.guidance import BankLimits
from companion.core.laws import Law
from companion.core.path import Infeasible, Mission, fillet_radius_m, mission_feasibility
from companion.sim.disturbances import INTENSITIES, ROLL_PRESETS, DisturbanceSpec, RollLoop
from companion.sim.dynamics import AirframeParams, WindParams

TOP_SCHEMA: Schema = {
    "name": Field("str", required=True),
    "paper": Field("str", "", choices=("", "S1", "S2", "S3")),
    "description": Field("str", ""),
    "duration_s": Field("float", 120.0, 1.0, 1e6),
    "seed": Field("int", 0, 0, 2**32 - 1),
}
RATES_SCHEMA: Schema = {
    "integration_hz": Field("float", 100.0, 10.0, 2000.0),
    "telemetry_hz": Field("float", 25.0, 0.5, 1000.0),
}
VEHICLE_SCHEMA: Schema = {
    "airspeed_m_s": Field("float", 25.0, 5.0, 100.0),
    "roll_tau_s": Field("float", 0.3, 0.01, 5.0),
    "roll_limit_deg": Field("float", 45.0, 5.0, 80.0),
    # the autopilot's roll loop (companion.sim.disturbances.RollLoop); a preset sets all four
    # and roll_tau_s from what the real autopilot showed
    "roll_preset": Field("str", "", choices=("", "ideal", "arduplane", "px4")),
    "roll_rate_limit_deg_s": Field("float", 0.0, 0.0, 1000.0, doc="0: none"),
    "roll_delay_s": Field("float", 0.0, 0.0, 2.0),
    "roll_noise_deg": Field("float", 0.0, 0.0, 10.0, doc="RMS bank tracking error"),
    "roll_noise_tau_s": Field("float", 0.5, 0.0, 100.0),
    "bank_bias_deg": Field("float", 0.0, -10.0, 10.0,
                           doc="bank flown minus bank commanded in steady state (a roll-"
                               "controller error or a rigging trim): for the integral action"),
}
WIND_SCHEMA: Schema = {
    "speed_m_s": Field("float", 0.0, 0.0, 50.0),
    "from_deg": Field("float", 0.0, -360.0, 360.0),
    "gust_sigma_m_s": Field("float", 0.0, 0.0, 20.0),
    "gust_tau_s": Field("float", 3.0, 0.1, 100.0),
}
NOISE_SCHEMA: Schema = {
    "pos_sigma_m": Field("float", 0.0, 0.0, 100.0),
    "vel_sigma_m_s": Field("float", 0.0, 0.0, 20.0),
    "gps_sigma_m": Field("float", 0.0, 0.0, 100.0, doc="correlated (Gauss-Markov) RMS"),
    "gps_tau_s": Field("float", 2.0, 0.0, 3600.0),
    "latency_s": Field("float", 0.0, 0.0, 5.0, doc="telemetry age when guidance sees it"),
    "airspeed_bias_m_s": Field("float", 0.0, -20.0, 20.0),
}
TURBULENCE_SCHEMA: Schema = {
    "intensity": Field("str", "none", choices=INTENSITIES),
    "scale": Field("float", 1.0, 0.0, 10.0),
}
GUST_SCHEMA: Schema = {
    "amplitude_m_s": Field("float", 0.0, 0.0, 50.0),
    "length_m": Field("float", 50.0, 1.0, 10000.0),
    "start_s": Field("float", 0.0, 0.0, 1e6),
    "from_deg": Field("float", 0.0, -360.0, 360.0),
}
START_SCHEMA: Schema = {
    "north_m": Field("float", 0.0),
    "east_m": Field("float", 0.0),
    "alt_m": Field("float", 100.0, -500.0, 20000.0),
    "heading_deg": Field("float", 0.0, -360.0, 360.0),
}
METRICS_SCHEMA: Schema = {
    "settle_band_m": Field("float", 1.0, 0.01, 1000.0),
    "steady_from_s": Field("float", -1.0, -1.0, 1e6, doc="-1: the last half of the run"),
}
SECTIONS = {"rates", "vehicle", "wind", "noise", "start", "path", "guidance", "lqr", "l1",
            "linear", "npfg", "metrics", "turbulence", "gust"}
LAW_TABLES = ("lqr", "l1", "linear", "npfg")

NO_REACH_LIMITS = PathLimits(math.inf, math.inf)


@dataclass(frozen=True)
class Scenario:
    name: str
    paper: str
    duration_s: float
    seed: int
    integration_hz: float
    telemetry_hz: float
    guidance_hz: float
    airframe: AirframeParams
    wind: WindParams
    pos_sigma_m: float
    vel_sigma_m_s: float
    start_north_m: float
    start_east_m: float
    start_alt_m: float
    start_heading_rad: float
    mission: Mission
    law_name: str
    bank: BankLimits
    settle_band_m: float
    steady_from_s: float
    tables: dict[str, Any]
    origin: str
    disturbances: DisturbanceSpec = DisturbanceSpec()
    turn_radius_m: float = 0.0

    def law(self, name: str | None = None) -> Law:
        return build_law(name or self.law_name, self.tables, self.origin, self.bank)

    def infeasible(self) -> tuple[Infeasible, ...]:
        """What this scenario's mission cannot fly at its airspeed, in its steady wind,
        within the bank limit (:func:`companion.core.path.mission_feasibility`)."""
        return mission_feasibility(self.mission, self.airframe.trim_airspeed_m_s,
                                   self.wind.speed_m_s, self.bank.limit_rad, self.turn_radius_m)

    def infeasible_lines(self) -> list[str]:
        """:meth:`infeasible` as one line each, naming the segment."""
        return [f"path[{x.segment}]: {x.reason}" if x.segment >= 0 else x.reason
                for x in self.infeasible()]

    @property
    def lqr_d_b_m(self) -> float:
        return float(self.tables.get("lqr", {}).get("d_b_m", 10.0))


def _roll_loop(veh: dict[str, Any]) -> RollLoop:
    """The roll loop from [vehicle]: a named preset, or the explicit keys."""
    if veh["roll_preset"]:
        return ROLL_PRESETS[veh["roll_preset"]]
    return RollLoop(veh["roll_tau_s"], math.radians(veh["roll_rate_limit_deg_s"]),
                    veh["roll_delay_s"], math.radians(veh["roll_noise_deg"]),
                    veh["roll_noise_tau_s"])


def _bank_limits(guid: dict[str, Any], veh: dict[str, Any], origin: str) -> BankLimits:
    """[guidance]'s bank limits, which must not exceed the airframe's roll limit."""
    bank = build_bank_limits(guid)
    if bank.limit_rad > math.radians(veh["roll_limit_deg"]):
        raise InputError(
            f"{origin}: guidance.bank_limit_deg {guid['bank_limit_deg']} exceeds the airframe's "
            f"vehicle.roll_limit_deg {veh['roll_limit_deg']}"
        )
    return bank


def _airframe(veh: dict[str, Any], roll: RollLoop) -> AirframeParams:
    """The simulated airframe from [vehicle] (degrees at the edge, radians inside)."""
    return AirframeParams(
        trim_airspeed_m_s=veh["airspeed_m_s"],
        roll_tau_s=roll.tau_s,
        roll_limit_rad=math.radians(veh["roll_limit_deg"]),
        roll_rate_limit_rad_s=roll.rate_limit_rad_s,
        bank_bias_rad=math.radians(veh["bank_bias_deg"]),
    )


def _wind(wind: dict[str, Any]) -> WindParams:
    """The steady wind and Gauss-Markov gust from [wind]."""
    return WindParams(
        speed_m_s=wind["speed_m_s"],
        from_rad=math.radians(wind["from_deg"]),
        gust_sigma_m_s=wind["gust_sigma_m_s"],
        gust_tau_s=wind["gust_tau_s"],
    )


def _disturbances(turb: dict[str, Any], gust: dict[str, Any], noise: dict[str, Any],
                  roll: RollLoop) -> DisturbanceSpec:
    """The disturbances from [turbulence], [gust], [noise] and the roll loop."""
    return DisturbanceSpec(
        turbulence=turb["intensity"], turbulence_scale=turb["scale"],
        gust_amplitude_m_s=gust["amplitude_m_s"], gust_length_m=gust["length_m"],
        gust_start_s=gust["start_s"], gust_from_rad=math.radians(gust["from_deg"]),
        gps_sigma_m=noise["gps_sigma_m"], gps_tau_s=noise["gps_tau_s"],
        latency_s=noise["latency_s"], airspeed_bias_m_s=noise["airspeed_bias_m_s"],
        roll=roll,
    )


def load_scenario(path: str | Path) -> Scenario:
    origin = str(path)
    raw = load_toml(path)
    return parse_scenario(raw, origin)


def parse_scenario(raw: dict[str, Any], origin: str) -> Scenario:
    top_keys = set(TOP_SCHEMA)
    check_keys(raw, top_keys | SECTIONS, "", origin)
    top = validate({k: v for k, v in raw.items() if k in top_keys}, TOP_SCHEMA, "", origin)
    rates = validate(raw.get("rates"), RATES_SCHEMA, "rates.", origin)
    veh = validate(raw.get("vehicle"), VEHICLE_SCHEMA, "vehicle.", origin)
    wind = validate(raw.get("wind"), WIND_SCHEMA, "wind.", origin)
    noise = validate(raw.get("noise"), NOISE_SCHEMA, "noise.", origin)
    start = validate(raw.get("start"), START_SCHEMA, "start.", origin)
    guid = validate(raw.get("guidance"), GUIDANCE_SCHEMA, "guidance.", origin)
    met = validate(raw.get("metrics"), METRICS_SCHEMA, "metrics.", origin)
    turb = validate(raw.get("turbulence"), TURBULENCE_SCHEMA, "turbulence.", origin)
    gust = validate(raw.get("gust"), GUST_SCHEMA, "gust.", origin)
    roll = _roll_loop(veh)
    if wind["gust_sigma_m_s"] > 0.0 and (turb["intensity"] != "none" or gust["amplitude_m_s"]):
        raise InputError(f"{origin}: wind.gust_sigma_m_s excludes [turbulence] and [gust]")
    if "path" not in raw:
        raise InputError(f"{origin}: missing [[path]]")
    mission = build_mission(raw["path"], origin)
    bank = _bank_limits(guid, veh, origin)
    # the same feasibility check as `companion run` (R_min against speed and bank limit); an
    # offline scenario has no home to stay near, so no reach limits
    check_mission_flyable(mission, veh["airspeed_m_s"], bank.limit_rad, origin, NO_REACH_LIMITS)
    tables = {k: raw.get(k, {}) for k in LAW_TABLES}
    turn_r = guid["turn_radius_m"] if guid["turn_radius_m"] > 0 else fillet_radius_m(
        veh["airspeed_m_s"], wind["speed_m_s"], bank.limit_rad)
    sc = Scenario(
        name=top["name"],
        paper=top["paper"],
        duration_s=top["duration_s"],
        seed=top["seed"],
        integration_hz=rates["integration_hz"],
        telemetry_hz=rates["telemetry_hz"],
        guidance_hz=guid["rate_hz"],
        airframe=_airframe(veh, roll),
        wind=_wind(wind),
        pos_sigma_m=noise["pos_sigma_m"],
        vel_sigma_m_s=noise["vel_sigma_m_s"],
        start_north_m=start["north_m"],
        start_east_m=start["east_m"],
        start_alt_m=start["alt_m"],
        start_heading_rad=math.radians(start["heading_deg"]),
        mission=mission,
        law_name=guid["law"],
        bank=bank,
        settle_band_m=met["settle_band_m"],
        steady_from_s=met["steady_from_s"] if met["steady_from_s"] >= 0 else top["duration_s"] / 2,
        tables=tables,
        origin=origin,
        disturbances=_disturbances(turb, gust, noise, roll),
        turn_radius_m=turn_r,
    )
    for name in LAW_TABLES:
        sc.law(name)  # validates each law's table now, not mid-run
    return sc
