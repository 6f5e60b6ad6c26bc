"""Geodetic <-> local NED around a reference point: WGS-84 (pyproj) or ArduPilot's spherical
flat earth.

Two models, chosen by ``LocalFrame.model`` (the config key ``[companion] geodesy``):

``wgs84``      (default, the real world) a topocentric (east, north, up) frame tangent to the
               WGS-84 ellipsoid at the reference point, re-ordered to NED: north_m, east_m,
               down_m. Exact; what a GNSS position means. Geodetic -> local is closed form
               (geodetic -> ECEF, then the rotation about the anchor's ECEF point: PROJ's
               ``cart`` and ``topocentric`` steps, whose results it matches to 1e-9 m;
               tests/test_geo_wgs84.py); local -> geodetic is PROJ's pipeline (pyproj),
               imported on the first use, as only the demo and the mock need it.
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
from typing import Any

import numpy as np

GEODESY_MODELS = ("wgs84", "spherical")
WGS84_A_M = 6378137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
_WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
ARDUPILOT_EARTH_RADIUS_M = 6378100.0
_M_PER_DEG = ARDUPILOT_EARTH_RADIUS_M * math.pi / 180.0


def _ecef(lat_deg: Any, lon_deg: Any, h_m: Any) -> tuple[Any, Any, Any]:
    """Geodetic (deg, deg, m above the ellipsoid) -> WGS-84 ECEF (m): N = a / sqrt(1 -
    e^2 sin^2 lat), X = (N + h) cos lat cos lon, Y = (N + h) cos lat sin lon,
    Z = (N (1 - e^2) + h) sin lat (PROJ's cart). Floats or arrays."""
    p, lam = np.radians(lat_deg), np.radians(lon_deg)
    sp, cp = np.sin(p), np.cos(p)
    n = WGS84_A_M / np.sqrt(1.0 - _WGS84_E2 * sp * sp)
    r = (n + h_m) * cp
    return r * np.cos(lam), r * np.sin(lam), (n * (1.0 - _WGS84_E2) + h_m) * sp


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
    # the anchor's ECEF point (m) and the ECEF -> ENU rotation's sines and cosines (wgs84)
    _enu: tuple[float, ...] | None = field(init=False, repr=False, compare=False)
    _inv: Any = field(init=False, repr=False, compare=False)  # pyproj Transformer, on first use

    def __post_init__(self) -> None:
        # plain floats: a numpy scalar's repr under numpy 2 is "np.float64(47.4)", which PROJ
        # reads as no +lat_0 at all (a frame silently anchored at 0 N 0 E)
        for name in ("lat0_deg", "lon0_deg", "alt0_m"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.model not in GEODESY_MODELS:
            raise ValueError(f"geodesy model {self.model!r}: one of {', '.join(GEODESY_MODELS)}")
        enu = None
        if self.model == "wgs84":
            x0, y0, z0 = (float(v) for v in _ecef(self.lat0_deg, self.lon0_deg, self.alt0_m))
            p, lam = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
            enu = (x0, y0, z0, math.sin(p), math.cos(p), math.sin(lam), math.cos(lam))
        object.__setattr__(self, "_enu", enu)
        object.__setattr__(self, "_inv", None)

    def _wgs84_to_ned(self, lat: Any, lon: Any, alt: Any) -> tuple[Any, Any, Any]:
        """ECEF -> topocentric ENU: the rotation about the anchor (PROJ's topocentric)."""
        assert self._enu is not None
        x0, y0, z0, sp, cp, sl, cl = self._enu
        x, y, z = _ecef(lat, lon, alt)
        dx, dy, dz = x - x0, y - y0, z - z0
        east = -sl * dx + cl * dy
        t = cl * dx + sl * dy
        north = -sp * t + cp * dz
        up = cp * t + sp * dz
        return north, east, -up

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Geodetic (deg, deg, m) -> (north_m, east_m, down_m)."""
        if self._enu is None:
            n, e, d = self._sph_to_ned(lat_deg, lon_deg, alt_m)
        else:
            n, e, d = self._wgs84_to_ned(lat_deg, lon_deg, alt_m)
        return float(n), float(e), float(d)

    def to_geodetic(
        self, north_m: float, east_m: float, down_m: float = 0.0
    ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) -> geodetic (lat_deg, lon_deg, alt_m)."""
        if self._enu is None:
            # ArduPilot's Location::offset: the longitude scaled at the mid latitude
            dlat = north_m / _M_PER_DEG
            dlon = east_m / (_M_PER_DEG * float(_lon_scale(self.lat0_deg + 0.5 * dlat)))
            return self.lat0_deg + dlat, self._wrap_lon(self.lon0_deg + dlon), self.alt0_m - down_m
        lon, lat, alt = self._pipeline().transform(east_m, north_m, -down_m,
                                                   direction="INVERSE")
        return float(lat), float(lon), float(alt)

    def _pipeline(self) -> Any:
        """PROJ's geodetic -> topocentric pipeline for this anchor (built on first use)."""
        if self._inv is None:
            from pyproj import Transformer

            object.__setattr__(self, "_inv", Transformer.from_pipeline(
                "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                "+step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
                f"+lon_0={self.lon0_deg!r} +h_0={self.alt0_m!r}"))
        return self._inv

    def to_ned_arrays(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`to_ned` for log replay."""
        lat = np.asarray(lat_deg, float)
        lon = np.asarray(lon_deg, float)
        alt = np.asarray(alt_m, float)
        if self._enu is None:
            n, e, d = self._sph_to_ned(lat, lon, alt)
        else:
            n, e, d = self._wgs84_to_ned(lat, lon, alt)
        return np.asarray(n), np.asarray(e), np.asarray(d)

    def _sph_to_ned(self, lat: float | np.ndarray, lon: float | np.ndarray,
                    alt: float | np.ndarray) -> tuple:
        dlon = (np.asarray(lon) - self.lon0_deg + 180.0) % 360.0 - 180.0
        north = (np.asarray(lat) - self.lat0_deg) * _M_PER_DEG
        east = dlon * _M_PER_DEG * _lon_scale(0.5 * (np.asarray(lat) + self.lat0_deg))
        return north, east, self.alt0_m - np.asarray(alt)

    @staticmethod
    def _wrap_lon(lon: float) -> float:
        return (lon + 180.0) % 360.0 - 180.0
