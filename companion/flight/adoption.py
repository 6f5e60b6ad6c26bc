"""The autopilot's parameters at start, adopted into the flight config: the state of the read
and the config it leaves (:mod:`companion.flight.autopilot_params` decides the values)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from enum import Enum

from companion.flight import autopilot_params
from companion.flight.config import CompanionConfig
from companion.mavlink.session import MavlinkSession, ParamsRead


class ParamsState(Enum):
    OFF = "off"  # not read (read_autopilot_params = false)
    WAITING = "waiting"  # for the autopilot
    READING = "reading"
    DONE = "done"


def adopted_config(cfg: CompanionConfig, agreed: autopilot_params.Agreed) -> CompanionConfig:
    """cfg with the agreed bank limit, cruise airspeed and loiter radius; the law's capture
    budget is a share of g tan(bank limit), so that share is kept."""
    law = cfg.law
    acc = getattr(law, "capture_accel_m_s2", None)
    if acc is not None and agreed.bank_limit_rad != cfg.bank.limit_rad:
        scale = math.tan(agreed.bank_limit_rad) / math.tan(cfg.bank.limit_rad)
        law = replace(law, capture_accel_m_s2=acc * scale)  # type: ignore[type-var]
    return replace(cfg, law=law, bank=replace(cfg.bank, limit_rad=agreed.bank_limit_rad),
                   cruise_airspeed_m_s=agreed.cruise_airspeed_m_s,
                   default_loiter_radius_m=agreed.loiter_radius_m)


class ParamsAdoption:
    def __init__(self, cfg: CompanionConfig, notify: Callable[..., None]) -> None:
        self.state = ParamsState.WAITING if cfg.read_autopilot_params else ParamsState.OFF
        self.notify = notify
        self.refusal: str | None = None  # one line: the config exceeds the autopilot
        self.values: dict[str, float] = {}

    def start(self, session: MavlinkSession, flavour_name: str, now_s: float) -> bool:
        """Ask for the parameters; False when they are not to be read (go on at once)."""
        if self.state is not ParamsState.WAITING:
            return False
        self.state = ParamsState.READING
        session.read_params(autopilot_params.param_names(flavour_name), now_s)
        return True

    def on_read(self, ev: ParamsRead, cfg: CompanionConfig,
                flavour_name: str) -> CompanionConfig | None:
        """The config to fly with once the parameters came, or None if not expected. Fly with
        the autopilot's values where the config left them unset; announce every
        disagreement; refuse to engage beyond the autopilot's limits."""
        if self.state is not ParamsState.READING:
            return None
        self.state = ParamsState.DONE
        self.values = dict(ev.values)
        want = autopilot_params.Wanted(cfg.bank.limit_rad, cfg.cruise_airspeed_m_s,
                                       cfg.default_loiter_radius_m, cfg.setpoint_rate_hz,
                                       cfg.unset)
        agreed = autopilot_params.reconcile(flavour_name, want, ev.values)
        for text in agreed.notices:
            # disagreements go to the GCS as well: the pilot should see them before engaging
            self.notify(text, gcs=text.startswith("config ") or text.startswith("the autopilot"))
        if agreed.refusal is not None:
            self.refusal = agreed.refusal
            self.notify(agreed.refusal)
        return adopted_config(cfg, agreed)
