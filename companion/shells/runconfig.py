"""The companion's config file (TOML) for ``companion run`` and ``companion demo``.

Sections and keys (units in the names; degrees only here):

[connection]  connect (str, "udpin:127.0.0.1:14550"), sysid (1), compid (191),
              target_sysid (0 = the first autopilot heard), target_compid (0 = any)
[companion]   setpoint_rate_hz (25), stale_after_s (0.5), engage (false),
              cruise_airspeed_m_s (25), cruise_alt_m (-1 = hold the altitude at engage),
              default_loiter_radius_m (80), prestream_s (1.0), link_timeout_s (3.0),
              read_autopilot_params (true), live_values_hz (5; NAMED_VALUE_FLOAT, 0 = off)
              Left unset, cruise_airspeed_m_s, default_loiter_radius_m and
              guidance.bank_limit_deg are taken from the autopilot's parameters at start
              (companion.flight.autopilot_params); set, they are checked against them
[telemetry]   position_hz (25), attitude_hz (10), vfr_hud_hz (4), mission_current_hz (1),
              nav_controller_hz (0 = leave as is)
[mission]     source ("autopilot" | "file" | "config"), file (path, .plan or .waypoints),
              origin_lat_deg / origin_lon_deg / origin_alt_m (the local frame of [[path]];
              default: the first position fix)
[[path]]      with source = "config": lines and orbits in local NED metres (see
              companion.config.settings)
[guidance]    law, bank_limit_deg, bank_slew_deg_s   [lqr] [l1] [linear] as in scenarios
[failsafe]    stale_action ("stop" | "wings_level" | "mode"), stale_mode ("LOITER" | "RTL"),
              wings_level_s (5), abort_xtrack_m (1000; 0 = never), abort_mode ("LOITER" |
              "RTL" | "AUTO" | "none"), max_ground_speed_m_s (80), max_jump_m (100)
[signing]     key_file (path: 32 bytes or 64 hex digits), passphrase (sha256 of it, as
              MAVProxy), require (true: refuse unsigned frames; forged ones always)
[log]         tlog (path; "" = a new file in ~/.local/share/guidance-companion/tlogs), record
              (true); an existing tlog is never overwritten
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.config.schema import Field, Schema, check_keys, load_toml, validate
from companion.config.settings import (
    GUIDANCE_SCHEMA,
    build_bank_limits,
    build_law,
    build_mission,
    check_mission_flyable,
)
from companion.core.errors import InputError
from companion.flight.config import EngageConfig
from companion.flight.controller import CompanionConfig, FailsafeConfig
from companion.flight.missions import read_mission_file
from companion.mavlink.session import SessionConfig
from companion.mavlink.signing import key_from_passphrase, load_key_file
from companion.mavlink.wire import M
from companion.shells.transport import Endpoint, parse_endpoint

CONNECTION_SCHEMA: Schema = {
    "connect": Field("str", "udpin:127.0.0.1:14550"),
    "sysid": Field("int", 1, 1, 255),
    "compid": Field("int", 191, 1, 255),
    "target_sysid": Field("int", 0, 0, 255),
    "target_compid": Field("int", 0, 0, 255),
}
COMPANION_SCHEMA: Schema = {
    "setpoint_rate_hz": Field("float", 25.0, 2.0, 100.0),
    "stale_after_s": Field("float", 0.5, 0.05, 10.0),
    "engage": Field("bool", False),
    "cruise_airspeed_m_s": Field("float", 25.0, 5.0, 100.0),
    "cruise_alt_m": Field("float", -1.0, -1.0, 10000.0),
    "default_loiter_radius_m": Field("float", 80.0, 10.0, 10000.0),
    "prestream_s": Field("float", 1.0, 0.2, 10.0),
    "link_timeout_s": Field("float", 3.0, 0.5, 60.0),
    "read_autopilot_params": Field("bool", True),
    "live_values_hz": Field("float", 5.0, 0.0, 50.0),
}
TELEMETRY_SCHEMA: Schema = {
    "position_hz": Field("float", 25.0, 1.0, 100.0),
    "attitude_hz": Field("float", 10.0, 0.0, 100.0),
    "vfr_hud_hz": Field("float", 4.0, 0.0, 50.0),
    "mission_current_hz": Field("float", 1.0, 0.0, 10.0),
    "nav_controller_hz": Field("float", 0.0, 0.0, 50.0),
    "heartbeat_hz": Field("float", 10.0, 0.0, 50.0),
    "extended_sys_state_hz": Field("float", 1.0, 0.0, 10.0),
}
ENGAGE_SCHEMA: Schema = {
    "min_height_m": Field("float", 30.0, 0.0, 10000.0),
    "min_airspeed_frac": Field("float", 0.75, 0.0, 2.0),
    "climb_done_m_s": Field("float", 1.0, 0.1, 20.0),
    "modes": Field("str", ",".join(EngageConfig().modes)),
    "state_file": Field("str", ""),
}
MISSION_SCHEMA: Schema = {
    "source": Field("str", "autopilot", choices=("autopilot", "file", "config")),
    "file": Field("str", ""),
    "origin_lat_deg": Field("float", -999.0, -999.0, 90.0),
    "origin_lon_deg": Field("float", -999.0, -999.0, 180.0),
    "origin_alt_m": Field("float", 0.0, -1000.0, 10000.0),
}
FAILSAFE_SCHEMA: Schema = {
    "stale_action": Field("str", "stop", choices=("stop", "wings_level", "mode")),
    "stale_mode": Field("str", "LOITER", choices=("LOITER", "RTL")),
    "wings_level_s": Field("float", 5.0, 0.5, 60.0),
    "abort_xtrack_m": Field("float", 1000.0, 0.0, 100000.0),
    "abort_mode": Field("str", "LOITER", choices=("LOITER", "RTL", "AUTO", "none")),
    "max_ground_speed_m_s": Field("float", 80.0, 5.0, 500.0),
    "max_jump_m": Field("float", 100.0, 1.0, 100000.0),
}
SIGNING_SCHEMA: Schema = {
    "key_file": Field("str", ""),
    "passphrase": Field("str", ""),
    "require": Field("bool", True),
}
LOG_SCHEMA: Schema = {
    "tlog": Field("str", ""),
    "record": Field("bool", True),
}
SECTIONS = {"connection", "companion", "telemetry", "mission", "path", "guidance", "lqr", "l1",
            "linear", "log", "failsafe", "signing", "engage"}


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


def _unset(raw: dict[str, Any]) -> frozenset[str]:
    """The values the config leaves to the autopilot's parameters."""
    comp, guid = raw.get("companion") or {}, raw.get("guidance") or {}
    out = set()
    if "bank_limit_deg" not in guid:
        out.add("bank_limit")
    if "cruise_airspeed_m_s" not in comp:
        out.add("cruise_airspeed")
    if "default_loiter_radius_m" not in comp:
        out.add("loiter_radius")
    return frozenset(out)


def load_run_config(path: str | None, overrides: dict[str, Any] | None = None) -> RunConfig:
    raw = load_toml(path) if path else {}
    return parse_run_config(raw, path or "defaults", overrides or {})


def parse_run_config(raw: dict[str, Any], origin: str, ov: dict[str, Any]) -> RunConfig:
    check_keys(raw, SECTIONS, "", origin)
    con = validate(raw.get("connection"), CONNECTION_SCHEMA, "connection.", origin)
    comp = validate(raw.get("companion"), COMPANION_SCHEMA, "companion.", origin)
    tel = validate(raw.get("telemetry"), TELEMETRY_SCHEMA, "telemetry.", origin)
    mis = validate(raw.get("mission"), MISSION_SCHEMA, "mission.", origin)
    guid = validate(raw.get("guidance"), GUIDANCE_SCHEMA, "guidance.", origin)
    log = validate(raw.get("log"), LOG_SCHEMA, "log.", origin)
    fs = validate(raw.get("failsafe"), FAILSAFE_SCHEMA, "failsafe.", origin)
    sig = validate(raw.get("signing"), SIGNING_SCHEMA, "signing.", origin)
    if ov.get("signing_passphrase"):
        sig["passphrase"] = ov["signing_passphrase"]
    if ov.get("signing_key_file"):
        sig["key_file"] = ov["signing_key_file"]
    key = None
    if sig["key_file"] and sig["passphrase"]:
        raise InputError(f"{origin}: signing: give key_file or passphrase, not both")
    if sig["key_file"]:
        key = load_key_file(sig["key_file"])
    elif sig["passphrase"]:
        key = key_from_passphrase(sig["passphrase"])
    if ov.get("connect"):
        con["connect"] = ov["connect"]
    if ov.get("engage"):
        comp["engage"] = True
    if ov.get("law"):
        guid["law"] = ov["law"]
    if ov.get("mission_file"):
        mis["source"], mis["file"] = "file", ov["mission_file"]
    if ov.get("tlog") is not None:
        log["tlog"] = ov["tlog"]
    endpoint = parse_endpoint(con["connect"])
    bank = build_bank_limits(guid)
    law = build_law(guid["law"], {k: raw.get(k, {}) for k in ("lqr", "l1", "linear")}, origin,
                    bank)
    rates = {
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: tel["position_hz"],
        M.MAVLINK_MSG_ID_ATTITUDE: tel["attitude_hz"],
        M.MAVLINK_MSG_ID_VFR_HUD: tel["vfr_hud_hz"],
        M.MAVLINK_MSG_ID_MISSION_CURRENT: tel["mission_current_hz"],
    }
    if tel["nav_controller_hz"] > 0:
        rates[M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT] = tel["nav_controller_hz"]
    if tel["heartbeat_hz"] > 0:  # a pilot's mode change seen within 1/heartbeat_hz
        rates[M.MAVLINK_MSG_ID_HEARTBEAT] = tel["heartbeat_hz"]
    if tel["extended_sys_state_hz"] > 0:  # the landed state
        rates[M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] = tel["extended_sys_state_hz"]
    eng = validate(raw.get("engage"), ENGAGE_SCHEMA, "engage.", origin)
    modes = tuple(m.strip().upper() for m in eng["modes"].split(",") if m.strip())
    policy = EngageConfig(eng["min_height_m"], eng["min_airspeed_frac"], eng["climb_done_m_s"],
                          modes)
    items: tuple[Any, ...] = ()
    local_mission = None
    path_origin = None
    source = {"autopilot": "autopilot", "file": "items", "config": "mission"}[mis["source"]]
    if mis["source"] == "file":
        if not mis["file"]:
            raise InputError(f"{origin}: mission.source = \"file\" needs mission.file")
        mfile = Path(mis["file"])
        if not mfile.is_absolute() and origin != "defaults" and not mfile.exists():
            mfile = Path(origin).parent / mfile
        items = tuple(read_mission_file(mfile))
        from companion.core.geo import LocalFrame
        from companion.flight.missions import items_to_mission

        if items:
            home = items[0]
            lm = items_to_mission(items, LocalFrame(home.lat_deg, home.lon_deg, home.alt_m),
                                  comp["default_loiter_radius_m"], origin=str(mfile))
            check_mission_flyable(lm.mission, comp["cruise_airspeed_m_s"],
                                  math.radians(guid["bank_limit_deg"]), str(mfile))
    elif mis["source"] == "config":
        if "path" not in raw:
            raise InputError(f"{origin}: mission.source = \"config\" needs [[path]]")
        local_mission = build_mission(raw["path"], origin)
        if mis["origin_lat_deg"] > -999 and mis["origin_lon_deg"] > -999:
            path_origin = (mis["origin_lat_deg"], mis["origin_lon_deg"], mis["origin_alt_m"])
    elif "path" in raw:
        raise InputError(f"{origin}: [[path]] is only used with mission.source = \"config\"")
    companion = CompanionConfig(
        law=law, bank=bank, setpoint_rate_hz=comp["setpoint_rate_hz"],
        stale_after_s=comp["stale_after_s"], telemetry_hz=rates, path_source=source,
        mission_items=items, local_mission=local_mission, origin=path_origin,
        default_loiter_radius_m=comp["default_loiter_radius_m"], engage=comp["engage"],
        prestream_s=comp["prestream_s"], cruise_airspeed_m_s=comp["cruise_airspeed_m_s"],
        cruise_alt_m=None if comp["cruise_alt_m"] < 0 else comp["cruise_alt_m"],
        failsafe=FailsafeConfig(**fs),
        read_autopilot_params=comp["read_autopilot_params"], live_values_hz=comp["live_values_hz"],
        unset=_unset(raw), engage_policy=policy,
    )
    if local_mission is not None:
        check_mission_flyable(local_mission, comp["cruise_airspeed_m_s"], bank.limit_rad, origin)
    session = SessionConfig(own_sysid=con["sysid"], own_compid=con["compid"],
                            target_sysid=con["target_sysid"], target_compid=con["target_compid"],
                            link_timeout_s=comp["link_timeout_s"], signing_key=key,
                            require_signing=sig["require"], signing_unix_time_s=time.time())
    return RunConfig(endpoint, session, companion, log["tlog"], log["record"], origin, raw,
                     state_file=eng["state_file"], handback=bool(ov.get("handback")))
