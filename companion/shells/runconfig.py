"""``companion run`` and ``companion demo``: a config file (TOML) to the objects that fly.

The keys, ranges and defaults of every section are in :mod:`companion.config.run_schema`; this
module only builds from the validated tables: the endpoint, the session's config (with the
signing key), the flight logic's config (law, path, failsafes) and the tlog settings.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.config.run_schema import RunTables, read_run_tables
from companion.config.schema import load_toml
from companion.config.settings import (
    PathLimits,
    build_bank_limits,
    build_law,
    build_mission,
    check_mission_flyable,
)
from companion.core.errors import InputError
from companion.core.path import fillet_radius_m
from companion.flight.config import EngageConfig
from companion.flight.controller import CompanionConfig, FailsafeConfig
from companion.flight.feasibility import check_items
from companion.flight.missions import read_mission_file
from companion.mavlink.session import SessionConfig
from companion.mavlink.signing import key_from_passphrase, load_key_file
from companion.mavlink.wire import M
from companion.shells.transport import Endpoint, parse_endpoint

# wind the automatic turn radius allows for in `run` (the scenario's own wind in `simulate`)
RUN_WIND_ALLOWANCE_M_S = 10.0


def _run_turn_radius(key_m: float, cruise_m_s: float, bank_limit_rad: float) -> float:
    """`run` flies the legs to their waypoints unless asked: turn_radius_m = 0 (the default)
    keeps ArduPilot's and PX4's waypoint geometry (and replay's); > 0 fillets the turns at that
    radius, -1 at the automatic one, (cruise + 10 m/s)^2 / (0.8 g tan(bank limit))."""
    if key_m < 0.0:
        return fillet_radius_m(cruise_m_s, RUN_WIND_ALLOWANCE_M_S, bank_limit_rad)
    return key_m


@dataclass(frozen=True)
class RunConfig:
    endpoint: Endpoint
    session: SessionConfig
    companion: CompanionConfig
    tlog: str
    record: bool
    origin: str = "defaults"
    raw: dict[str, Any] = field(default_factory=dict)
    state_file: str = ""  # the pilot-took-over latch; "": companion.shells.takeover's default
    handback: bool = False  # clear the latch at start (companion run --handback)


def load_run_config(path: str | None, overrides: dict[str, Any] | None = None) -> RunConfig:
    raw = load_toml(path) if path else {}
    return parse_run_config(raw, path or "defaults", overrides or {})


def parse_run_config(raw: dict[str, Any], origin: str, ov: dict[str, Any]) -> RunConfig:
    t = read_run_tables(raw, origin, ov)
    key = _signing_key(t.signing, origin)
    endpoint = parse_endpoint(t.connection["connect"])
    companion = _companion_config(t, origin)
    con = t.connection
    session = SessionConfig(own_sysid=con["sysid"], own_compid=con["compid"],
                            target_sysid=con["target_sysid"], target_compid=con["target_compid"],
                            link_timeout_s=t.companion["link_timeout_s"],
                            max_age_s=t.companion["max_telemetry_age_s"], signing_key=key,
                            require_signing=t.signing["require"], signing_unix_time_s=time.time())
    return RunConfig(endpoint, session, companion, t.log["tlog"], t.log["record"], origin, raw,
                     state_file=t.engage["state_file"], handback=bool(ov.get("handback")))


def _signing_key(sig: dict[str, Any], origin: str) -> bytes | None:
    if sig["key_file"] and sig["passphrase"]:
        raise InputError(f"{origin}: signing: give key_file or passphrase, not both")
    if sig["key_file"]:
        return load_key_file(sig["key_file"])
    if sig["passphrase"]:
        return key_from_passphrase(sig["passphrase"])
    return None


def _telemetry_rates(tel: dict[str, Any]) -> dict[int, float]:
    rates = {
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: tel["position_hz"],
        M.MAVLINK_MSG_ID_ATTITUDE: tel["attitude_hz"],
        M.MAVLINK_MSG_ID_VFR_HUD: tel["vfr_hud_hz"],
        M.MAVLINK_MSG_ID_MISSION_CURRENT: tel["mission_current_hz"],
        M.MAVLINK_MSG_ID_HOME_POSITION: tel["home_position_hz"],
    }
    if tel["nav_controller_hz"] > 0:
        rates[M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT] = tel["nav_controller_hz"]
    if tel["heartbeat_hz"] > 0:  # a pilot's mode change seen within 1/heartbeat_hz
        rates[M.MAVLINK_MSG_ID_HEARTBEAT] = tel["heartbeat_hz"]
    if tel["extended_sys_state_hz"] > 0:  # the landed state
        rates[M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] = tel["extended_sys_state_hz"]
    return rates


def _engage_policy(eng: dict[str, Any]) -> EngageConfig:
    modes = tuple(m.strip().upper() for m in eng["modes"].split(",") if m.strip())
    return EngageConfig(eng["min_height_m"], eng["min_airspeed_frac"], eng["climb_done_m_s"],
                        modes)


def _mission_file_items(t: RunTables, origin: str) -> tuple[Any, ...]:
    """The items of ``mission.file``, checked flyable before anything connects."""
    mis, comp = t.mission, t.companion
    if not mis["file"]:
        raise InputError(f"{origin}: mission.source = \"file\" needs mission.file")
    mfile = Path(mis["file"])
    if not mfile.is_absolute() and origin != "defaults" and not mfile.exists():
        mfile = Path(origin).parent / mfile
    items = tuple(read_mission_file(mfile))
    check_items(items, str(mfile), speed_m_s=comp["cruise_airspeed_m_s"],
                bank_limit_rad=math.radians(t.guidance["bank_limit_deg"]),
                loiter_radius_m=comp["default_loiter_radius_m"], limits=_limits(t))
    return items


def _limits(t: RunTables) -> PathLimits:
    return PathLimits(t.mission["max_leg_m"], t.mission["max_from_home_m"])


def _companion_config(t: RunTables, origin: str) -> CompanionConfig:
    comp, mis = t.companion, t.mission
    bank = build_bank_limits(t.guidance)
    law = build_law(t.guidance["law"], t.law_tables, origin, bank)
    items: tuple[Any, ...] = ()
    local_mission = None
    path_origin = None
    if mis["source"] == "file":
        items = _mission_file_items(t, origin)
    elif mis["source"] == "config":
        if t.path is None:
            raise InputError(f"{origin}: mission.source = \"config\" needs [[path]]")
        local_mission = build_mission(t.path, origin)
        check_mission_flyable(local_mission, comp["cruise_airspeed_m_s"], bank.limit_rad, origin,
                              _limits(t))
        if mis["origin_lat_deg"] > -999 and mis["origin_lon_deg"] > -999:
            path_origin = (mis["origin_lat_deg"], mis["origin_lon_deg"], mis["origin_alt_m"])
    elif t.path is not None:
        raise InputError(f"{origin}: [[path]] is only used with mission.source = \"config\"")
    source = {"autopilot": "autopilot", "file": "items", "config": "mission"}[mis["source"]]
    return CompanionConfig(
        law=law, bank=bank, setpoint_rate_hz=comp["setpoint_rate_hz"],
        stale_after_s=comp["stale_after_s"], telemetry_hz=_telemetry_rates(t.telemetry),
        path_source=source, mission_items=items, local_mission=local_mission,
        origin=path_origin, default_loiter_radius_m=comp["default_loiter_radius_m"],
        engage=comp["engage"], prestream_s=comp["prestream_s"],
        cruise_airspeed_m_s=comp["cruise_airspeed_m_s"],
        cruise_alt_m=None if comp["cruise_alt_m"] < 0 else comp["cruise_alt_m"],
        failsafe=FailsafeConfig(**t.failsafe),
        read_autopilot_params=comp["read_autopilot_params"],
        live_values_hz=comp["live_values_hz"], unset=t.unset,
        engage_policy=_engage_policy(t.engage), path_limits=_limits(t),
        turn_radius_m=_run_turn_radius(t.guidance["turn_radius_m"],
                                       comp["cruise_airspeed_m_s"], bank.limit_rad),
        geodesy=comp["geodesy"],
    )
