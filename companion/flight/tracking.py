"""Path tracking: the guidance law's state between fixes (the leg flown, the law's memory and
the last result), restarted from the first leg when a new path is taken. An orbit that
completes (LOITER_TURNS / TIME / TO_ALT) is left for the next leg once its exit condition
holds (:mod:`companion.core.loiter`); where the autopilot advances the mission itself (its
AUTO mode), the leg follows the autopilot's MISSION_CURRENT."""

from __future__ import annotations

import math

from companion.core.guidance import BankLimits, GuidanceResult, guidance_update
from companion.core.laws import Law
from companion.core.loiter import LoiterProgress, loiter_step
from companion.core.path import Orbit, mission_feasibility
from companion.flight.missions import LocalMission

WIND_TAU_S = 5.0  # the wind estimate's low-pass: heading and airspeed are noisy


class PathTracker:
    def __init__(self, law: Law, bank: BankLimits, turn_radius_m: float = 0.0) -> None:
        self.law = law
        self.bank = bank
        self.turn_radius_m = turn_radius_m
        self.leg = 0
        self.memory = 0.0
        self.result: GuidanceResult | None = None
        self._generation = 0
        self.loiter = LoiterProgress()
        self.completed: str | None = None  # what the last loiter exit was, for the notice
        self.wind_ne_m_s = (0.0, 0.0)
        self._feasible_key: tuple[int, int] | None = None

    def infeasible(self, mission: LocalMission, generation: int,
                   airspeed_m_s: float) -> tuple[str, ...]:
        """What the path cannot be flown as drawn in the estimated wind (the pure core's
        mission_feasibility), once per path and each 2 m/s step of the wind; () otherwise."""
        w = math.hypot(*self.wind_ne_m_s)
        key = (generation, int(w // 2.0))
        if key == self._feasible_key:
            return ()
        self._feasible_key = key
        found = mission_feasibility(mission.mission, airspeed_m_s, w, self.bank.limit_rad,
                                    self.turn_radius_m)
        return tuple(f"path[{x.segment}]: {x.reason}" if x.segment >= 0 else x.reason
                     for x in found)

    def observe_wind(self, v_ne_m_s: tuple[float, float], yaw_rad: float, airspeed_m_s: float,
                     cruise_airspeed_m_s: float, dt_s: float) -> None:
        """The wind the laws may use: ground velocity minus the air velocity along the nose,
        low-passed over WIND_TAU_S. Taken only from a plausible airspeed (at least 60% of the
        cruise airspeed, finite) and held within 1.5 x the airspeed, so a failed airspeed
        sensor cannot invent an excess wind; otherwise the estimate decays to none."""
        a = min(max(dt_s, 0.0) / WIND_TAU_S, 1.0)
        wn, we = self.wind_ne_m_s
        if (math.isfinite(airspeed_m_s) and math.isfinite(yaw_rad)
                and airspeed_m_s >= 0.6 * cruise_airspeed_m_s):
            mn = v_ne_m_s[0] - airspeed_m_s * math.cos(yaw_rad)
            me = v_ne_m_s[1] - airspeed_m_s * math.sin(yaw_rad)
            w = math.hypot(mn, me)
            cap = 1.5 * airspeed_m_s
            if w > cap:
                mn, me = mn * cap / w, me * cap / w
        else:
            mn, me = 0.0, 0.0
        self.wind_ne_m_s = (wn + a * (mn - wn), we + a * (me - we))

    def update(self, mission: LocalMission, generation: int, ne: tuple[float, float],
               v_ne_m_s: tuple[float, float], dt_s: float, bank_flown_rad: float,
               commanding: bool) -> bool:
        """One guidance step from a fix (north, east in m; velocity north, east in m/s);
        generation: the path's, a new one restarts at its first leg. True when the leg
        changed."""
        if generation != self._generation:
            self._generation = generation
            self._restart_at(0)
        prev_bank = bank_flown_rad  # not commanding: start from the bank actually flown
        if commanding and self.result is not None:
            prev_bank = self.result.bank_cmd_rad
        res = guidance_update(mission.mission, self.leg, ne[0], ne[1], v_ne_m_s[0], v_ne_m_s[1],
                              self.law, self.memory, prev_bank, dt_s, self.bank,
                              self.wind_ne_m_s[0], self.wind_ne_m_s[1], self.turn_radius_m)
        changed = res.error.leg_index != self.leg
        if changed:
            self.loiter = LoiterProgress()
        self.leg, self.memory, self.result = res.error.leg_index, res.memory, res
        return changed

    def _restart_at(self, leg: int) -> None:
        self.leg, self.memory, self.loiter = leg, 0.0, LoiterProgress()

    def loiter_exit(self, mission: LocalMission, ne: tuple[float, float],
                    v_ne_m_s: tuple[float, float], rel_alt_m: float, t_s: float) -> bool:
        """After ``update``: True when the orbit flown just completed (on to the next leg)."""
        rule = mission.exit_of(self.leg)
        seg = mission.mission.segments[self.leg]
        if rule is None or not isinstance(seg, Orbit):
            return False
        self.loiter, done = loiter_step(rule, self.loiter, seg.centre_n_m, seg.centre_e_m,
                                        seg.radius_m, seg.clockwise, ne[0], ne[1], v_ne_m_s[0],
                                        v_ne_m_s[1], rel_alt_m, t_s)
        if not done or self.leg + 1 >= len(mission.mission.segments):
            return False
        self.completed = {"turns": f"{rule.turns:g} turns", "time": f"{rule.time_s:g} s",
                          "alt": f"altitude {rule.alt_m:.0f} m"}[rule.kind]
        self._restart_at(self.leg + 1)
        return True

    def follow_autopilot(self, mission: LocalMission, seq: int) -> bool:
        """The autopilot flies its own mission: the leg ending at its current item (the first
        such, the run-in to a loiter). True when the leg changed."""
        seqs = mission.item_seq
        if seq not in seqs or (self.leg < len(seqs) and seqs[self.leg] == seq):
            return False
        self._restart_at(seqs.index(seq))
        return True
