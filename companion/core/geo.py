"""WGS-84 <-> local NED around a reference point, with pyproj.

The local frame is a topocentric (east, north, up) frame tangent to the WGS-84 ellipsoid at the
reference point, re-ordered to NED: north_m, east_m, down_m. Latitude/longitude are in degrees
only at this edge; altitudes are metres above the ellipsoid as given (MAVLink's AMSL altitude is
used as-is: over a few km the geoid offset is a constant that cancels in the local frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pyproj import Transformer


@dataclass(frozen=True)
class LocalFrame:
    """A local NED frame anchored at (lat0_deg, lon0_deg, alt0_m)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0
    _fwd: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pipeline = (
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
            f"+lon_0={self.lon0_deg!r} +h_0={self.alt0_m!r}"
        )
        object.__setattr__(self, "_fwd", Transformer.from_pipeline(pipeline))

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Geodetic (deg, deg, m) -> (north_m, east_m, down_m)."""
        e, n, u = self._fwd.transform(lon_deg, lat_deg, alt_m)
        return float(n), float(e), float(-u)

    def to_geodetic(
        self, north_m: float, east_m: float, down_m: float = 0.0
    ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) -> geodetic (lat_deg, lon_deg, alt_m)."""
        lon, lat, alt = self._fwd.transform(east_m, north_m, -down_m, direction="INVERSE")
        return float(lat), float(lon), float(alt)

    def to_ned_arrays(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`to_ned` for log replay."""
        e, n, u = self._fwd.transform(
            np.asarray(lon_deg, float), np.asarray(lat_deg, float), np.asarray(alt_m, float)
        )
        return np.asarray(n), np.asarray(e), -np.asarray(u)
