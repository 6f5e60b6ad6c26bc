"""Geodetic <-> local NED around a reference point: WGS-84 (pyproj) or ArduPilot's spherical
flat earth.

Two models, chosen by ``LocalFrame.model`` (the config key ``[companion] geodesy``):

``wgs84``      (default, the real world) a topocentric (east, north, up) frame tangent to the
               WGS-84 ellipsoid at the reference point, re-ordered to NED: north_m, east_m,
               down_m. Exact; what a GNSS position means.
``spherical``  ArduPilot's own flat-earth arithmetic (libraries/AP_Common/Location.cpp,
               get_distance_NE and offset): north = dlat x R pi/180, east = dlon x R pi/180 x
               cos(mid latitude), R = 6378100 m (RADIUS_OF_EARTH in AP_Math/definitions.h).
               ArduPilot's SITL world and its own cross-track error are computed this way; at
               35 deg south the two models differ by ~0.5% in north distances (about 1.3 m
               across a 600 m orbit's diameter, swinging twice per orbit), so match it when
               flying against ArduPilot SITL or comparing with the autopilot's xtrack_error.

Latitude/longitude are in degrees only at this edge; altitudes are metres above the
ellipsoid as given (MAVLink's AMSL altitude is used as-is: over a few km the geoid offset is
a constant that cancels in the local frame). In the spherical model down = alt0 - alt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pyproj import Transformer

GEODESY_MODELS = ("wgs84", "spherical")
ARDUPILOT_EARTH_RADIUS_M = 6378100.0
_M_PER_DEG = ARDUPILOT_EARTH_RADIUS_M * math.pi / 180.0


def _lon_scale(lat_deg: float | np.ndarray) -> float | np.ndarray:
    """ArduPilot's longitude_scale: cos(lat), kept above 0.01 near the poles."""
    return np.maximum(np.cos(np.radians(lat_deg)), 0.01)


@dataclass(frozen=True)
class LocalFrame:
    """A local NED frame anchored at (lat0_deg, lon0_deg, alt0_m); model: "wgs84" or
    "spherical" (see the module docstring)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0
    model: str = "wgs84"
    _fwd: Transformer | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # plain floats: a numpy scalar's repr under numpy 2 is "np.float64(47.4)", which PROJ
        # reads as no +lat_0 at all (a frame silently anchored at 0 N 0 E)
        for name in ("lat0_deg", "lon0_deg", "alt0_m"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.model not in GEODESY_MODELS:
            raise ValueError(f"geodesy model {self.model!r}: one of {', '.join(GEODESY_MODELS)}")
        fwd = None
        if self.model == "wgs84":
            pipeline = (
                "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                "+step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
                f"+lon_0={self.lon0_deg!r} +h_0={self.alt0_m!r}"
            )
            fwd = Transformer.from_pipeline(pipeline)
        object.__setattr__(self, "_fwd", fwd)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Geodetic (deg, deg, m) -> (north_m, east_m, down_m)."""
        if self._fwd is None:
            n, e, d = self._sph_to_ned(lat_deg, lon_deg, alt_m)
            return float(n), float(e), float(d)
        e, n, u = self._fwd.transform(lon_deg, lat_deg, alt_m)
        return float(n), float(e), float(-u)

    def to_geodetic(
        self, north_m: float, east_m: float, down_m: float = 0.0
    ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) -> geodetic (lat_deg, lon_deg, alt_m)."""
        if self._fwd is None:
            # ArduPilot's Location::offset: the longitude scaled at the mid latitude
            dlat = north_m / _M_PER_DEG
            dlon = east_m / (_M_PER_DEG * float(_lon_scale(self.lat0_deg + 0.5 * dlat)))
            return self.lat0_deg + dlat, self._wrap_lon(self.lon0_deg + dlon), self.alt0_m - down_m
        lon, lat, alt = self._fwd.transform(east_m, north_m, -down_m, direction="INVERSE")
        return float(lat), float(lon), float(alt)

    def to_ned_arrays(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`to_ned` for log replay."""
        lat = np.asarray(lat_deg, float)
        lon = np.asarray(lon_deg, float)
        alt = np.asarray(alt_m, float)
        if self._fwd is None:
            n, e, d = self._sph_to_ned(lat, lon, alt)
            return np.asarray(n), np.asarray(e), np.asarray(d)
        e, n, u = self._fwd.transform(lon, lat, alt)
        return np.asarray(n), np.asarray(e), -np.asarray(u)

    def _sph_to_ned(self, lat: float | np.ndarray, lon: float | np.ndarray,
                    alt: float | np.ndarray) -> tuple:
        dlon = (np.asarray(lon) - self.lon0_deg + 180.0) % 360.0 - 180.0
        north = (np.asarray(lat) - self.lat0_deg) * _M_PER_DEG
        east = dlon * _M_PER_DEG * _lon_scale(0.5 * (np.asarray(lat) + self.lat0_deg))
        return north, east, self.alt0_m - np.asarray(alt)

    @staticmethod
    def _wrap_lon(lon: float) -> float:
        return (lon + 180.0) % 360.0 - 180.0
