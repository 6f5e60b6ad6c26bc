"""The WGS-84 local frame's closed-form geodetic -> NED against PROJ's own pipeline (pyproj,
the oracle), and that the forward direction needs no pyproj at all (replay's start-up)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from conftest import ROOT
from pyproj import Transformer

from companion.core.geo import LocalFrame

ANCHORS = [(-35.363261, 149.165230, 584.0), (47.397742, 8.545594, 488.0), (0.0, 0.0, 0.0),
           (89.5, -170.0, 100.0), (-60.0, 179.9, -50.0), (64.0, -20.0, 2000.0)]


def _proj(lat0: float, lon0: float, h0: float) -> Transformer:
    return Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        "+step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}")


def test_forward_matches_proj_to_a_few_nanometres() -> None:
    rng = np.random.default_rng(7)
    worst = 0.0
    for lat0, lon0, h0 in ANCHORS:  # 55 km around each, -500 to +3000 m; across the antimeridian
        f = LocalFrame(lat0, lon0, h0)
        lat = np.clip(lat0 + rng.uniform(-0.5, 0.5, 500), -90.0, 90.0)
        lon = lon0 + rng.uniform(-0.5, 0.5, 500)
        alt = h0 + rng.uniform(-500.0, 3000.0, 500)
        e, n, u = _proj(lat0, lon0, h0).transform(lon, lat, alt)
        ours = np.column_stack(f.to_ned_arrays(lat, lon, alt))
        worst = max(worst, float(np.abs(ours - np.column_stack([n, e, -u])).max()))
        scalar = np.array([f.to_ned(a, b, c) for a, b, c in zip(lat[:40], lon[:40], alt[:40],
                                                                 strict=True)])
        np.testing.assert_allclose(scalar, ours[:40], rtol=0, atol=1e-9)
    assert worst <= 5e-9  # 2.2e-9 m measured (the -60, 179.9 anchor)


def test_geodetic_to_ned_imports_no_pyproj() -> None:
    code = ("import sys; from companion.core.geo import LocalFrame;"
            "f = LocalFrame(-35.36, 149.16, 584.0); f.to_ned(-35.35, 149.17, 600.0);"
            "f.to_ned_arrays([-35.35], [149.17], [600.0]);"
            "sys.exit('pyproj' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
