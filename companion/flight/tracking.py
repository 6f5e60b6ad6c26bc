"""Path tracking: the guidance law's state between fixes (the leg flown, the law's memory and
the last result), restarted from the first leg when a new path is taken."""

from __future__ import annotations

from companion.core.guidance import BankLimits, GuidanceResult, guidance_update
from companion.core.laws import Law
from companion.flight.missions import LocalMission


class PathTracker:
    def __init__(self, law: Law, bank: BankLimits) -> None:
        self.law = law
        self.bank = bank
        self.leg = 0
        self.memory = 0.0
        self.result: GuidanceResult | None = None
        self._generation = 0

    def update(self, mission: LocalMission, generation: int, ne: tuple[float, float],
               v_ne_m_s: tuple[float, float], dt_s: float, bank_flown_rad: float,
               commanding: bool) -> bool:
        """One guidance step from a fix (north, east in m; velocity north, east in m/s);
        generation: the path's, a new one restarts at its first leg. True when the leg
        changed."""
        if generation != self._generation:
            self._generation = generation
            self.leg, self.memory = 0, 0.0
        prev_bank = bank_flown_rad  # not commanding: start from the bank actually flown
        if commanding and self.result is not None:
            prev_bank = self.result.bank_cmd_rad
        res = guidance_update(mission.mission, self.leg, ne[0], ne[1], v_ne_m_s[0], v_ne_m_s[1],
                              self.law, self.memory, prev_bank, dt_s, self.bank)
        changed = res.error.leg_index != self.leg
        self.leg, self.memory, self.result = res.error.leg_index, res.memory, res
        return changed
