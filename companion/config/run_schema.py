"""The companion's config file (TOML) for ``companion run`` and ``companion demo``: every
section's keys, types, ranges and defaults, in one place, and the one pass that validates a
file (with the command line's overrides) into plain tables for the shells to build from.

Sections and keys (units in the names; degrees only here):

[connection]  connect (str, "udpin:127.0.0.1:14550"), sysid (1), compid (191),
              target_sysid (0 = the first autopilot heard), target_compid (0 = any)
[companion]   setpoint_rate_hz (25), stale_after_s (0.5), engage (false),
              cruise_airspeed_m_s (25), cruise_alt_m (-1 = hold the altitude at engage),
              default_loiter_radius_m (80), prestream_s (1.0), link_timeout_s (3.0),
              read_autopilot_params (true), live_values_hz (5; NAMED_VALUE_FLOAT, 0 = off),
              max_telemetry_age_s (0.5: older by the autopilot's own clock = stale)
              Left unset, cruise_airspeed_m_s, default_loiter_radius_m and
              guidance.bank_limit_deg are taken from the autopilot's parameters at start
              (companion.flight.autopilot_params); set, they are checked against them
[telemetry]   position_hz (25), attitude_hz (10), vfr_hud_hz (4), mission_current_hz (1),
              home_position_hz (0.5: the path's anchor), nav_controller_hz (0); any rate 0 =
              leave the autopilot's rate as it is (no SET_MESSAGE_INTERVAL is sent)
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

from dataclasses import dataclass
from typing import Any

from companion.config.schema import Field, Schema, check_keys, validate
from companion.config.settings import GUIDANCE_SCHEMA
from companion.core.geo import GEODESY_MODELS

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
    # A time-stamped message (GLOBAL_POSITION_INT, ATTITUDE, POSITION_TARGET_GLOBAL_INT) whose
    # time_boot is further behind the autopilot's clock than this is stale: never steered on
    # (companion.mavlink.session.BootClock). 0.5 s: the same bound as stale_after_s (no data
    # older than it in a setpoint), 12.5 m of travel at 25 m/s, and a phase lag of
    # 360 deg * 0.5 / 17 = 11 deg at the L1 period (NAVL1_PERIOD 17 s); below PX4's offboard
    # loss (COM_OF_LOSS_T 1 s) and ArduPlane's GUIDED_TIMEOUT (3 s), so the companion stops
    # before the autopilot's own timeout acts; well above a radio's jitter (the age counts
    # only the delay beyond that of the least delayed message).
    "max_telemetry_age_s": Field("float", 0.5, 0.05, 5.0,
                                 doc="telemetry older than this by the autopilot's clock: stale"),
    "read_autopilot_params": Field("bool", True),
    "live_values_hz": Field("float", 5.0, 0.0, 50.0),
    "geodesy": Field("str", "wgs84", choices=GEODESY_MODELS,
                     doc="local frame: wgs84 (the real world) or spherical (ArduPilot SITL's)"),
}
TELEMETRY_SCHEMA: Schema = {
    "position_hz": Field("float", 25.0, 1.0, 100.0),
    "attitude_hz": Field("float", 10.0, 0.0, 100.0),
    "vfr_hud_hz": Field("float", 4.0, 0.0, 50.0),
    "mission_current_hz": Field("float", 1.0, 0.0, 10.0),
    "home_position_hz": Field("float", 0.5, 0.0, 10.0),
    "nav_controller_hz": Field("float", 0.0, 0.0, 50.0),
    "heartbeat_hz": Field("float", 10.0, 0.0, 50.0),
    "extended_sys_state_hz": Field("float", 1.0, 0.0, 10.0),
}
ENGAGE_SCHEMA: Schema = {
    "min_height_m": Field("float", 30.0, 0.0, 10000.0),
    "min_airspeed_frac": Field("float", 0.75, 0.0, 2.0),
    "climb_done_m_s": Field("float", 1.0, 0.1, 20.0),
    "modes": Field("str", "AUTO,LOITER,TAKEOFF,AUTO_MISSION,AUTO_LOITER,AUTO_TAKEOFF"),
    "state_file": Field("str", ""),
}
MISSION_SCHEMA: Schema = {
    "source": Field("str", "autopilot", choices=("autopilot", "file", "config")),
    "file": Field("str", ""),
    "origin_lat_deg": Field("float", -999.0, -999.0, 90.0),
    "origin_lon_deg": Field("float", -999.0, -999.0, 180.0),
    "origin_alt_m": Field("float", 0.0, -1000.0, 10000.0),
    "max_leg_m": Field("float", 20_000.0, 10.0, 1e6),
    "max_from_home_m": Field("float", 50_000.0, 10.0, 1e6),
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
            "linear", "npfg", "log", "failsafe", "signing", "engage"}

# the sections validated here, by name (the law tables [lqr] [l1] [linear] go to build_law)
SCHEMAS: dict[str, Schema] = {
    "connection": CONNECTION_SCHEMA, "companion": COMPANION_SCHEMA,
    "telemetry": TELEMETRY_SCHEMA, "mission": MISSION_SCHEMA, "guidance": GUIDANCE_SCHEMA,
    "failsafe": FAILSAFE_SCHEMA, "engage": ENGAGE_SCHEMA, "signing": SIGNING_SCHEMA,
    "log": LOG_SCHEMA,
}

def default(schema: Schema, key: str) -> Any:
    """The one default of ``key``: dataclasses built from these tables take theirs from here."""
    return schema[key].default


@dataclass(frozen=True)
class RunTables:
    """A run config, validated: one dict per section (defaults filled in, overrides applied),
    the raw [[path]] and [lqr]/[l1]/[linear] tables, and the values left to the autopilot."""

    connection: dict[str, Any]
    companion: dict[str, Any]
    telemetry: dict[str, Any]
    mission: dict[str, Any]
    guidance: dict[str, Any]
    failsafe: dict[str, Any]
    engage: dict[str, Any]
    signing: dict[str, Any]
    log: dict[str, Any]
    law_tables: dict[str, Any]
    path: Any
    unset: frozenset[str]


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


# command-line override -> (section, key); a true/non-empty value replaces the file's
_OVERRIDES = {
    "connect": ("connection", "connect"), "engage": ("companion", "engage"),
    "law": ("guidance", "law"), "signing_passphrase": ("signing", "passphrase"),
    "signing_key_file": ("signing", "key_file"),
}


def read_run_tables(raw: dict[str, Any], origin: str, ov: dict[str, Any]) -> RunTables:
    """Validate every section of ``raw`` (refusing unknown sections and keys) and apply the
    command line's overrides ``ov``."""
    check_keys(raw, SECTIONS, "", origin)
    t = {name: validate(raw.get(name), sch, f"{name}.", origin) for name, sch in SCHEMAS.items()}
    for opt, (section, key) in _OVERRIDES.items():
        if ov.get(opt):
            t[section][key] = True if opt == "engage" else ov[opt]
    if ov.get("mission_file"):
        t["mission"]["source"], t["mission"]["file"] = "file", ov["mission_file"]
    if ov.get("tlog") is not None:
        t["log"]["tlog"] = ov["tlog"]
    return RunTables(**t, law_tables={k: raw.get(k, {}) for k in ("lqr", "l1", "linear", "npfg")},
                     path=raw.get("path"), unset=_unset(raw))
