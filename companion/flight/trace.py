"""The companion's flight trace: one row per position fix, in a preallocated ring buffer
(numpy), so a long flight (a soak) uses constant memory. Flights shorter than the capacity are
kept whole; longer ones keep their last ``capacity`` fixes."""

from __future__ import annotations

import numpy as np

COLUMNS = ("t_s", "north_m", "east_m", "ys_m", "v_ys_m_s", "leg", "bank_cmd_rad", "bank_rad",
           "commanding", "guided")


class TraceBuffer:
    def __init__(self, capacity: int = 40_000) -> None:
        self.capacity = capacity
        self._data = np.zeros((capacity, len(COLUMNS)))
        self._n = 0  # rows ever written

    def append(self, *row: float) -> None:
        self._data[self._n % self.capacity] = row
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    @property
    def wrapped(self) -> bool:
        return self._n > self.capacity

    def columns(self) -> dict[str, np.ndarray]:
        """The kept rows in time order, one array per column."""
        if self._n <= self.capacity:
            d = self._data[: self._n]
        else:
            k = self._n % self.capacity
            d = np.concatenate([self._data[k:], self._data[:k]])
        return {name: d[:, i] for i, name in enumerate(COLUMNS)}
