"""Geodesy: latitude/longitude/altitude → local ENU against closed forms on the equator and
against an ECEF computation written here from the WGS84 definition; the origin policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree.io import GeodeticPoint, LocalEnu, ReadError, enu_to_geodetic, geodetic_to_enu

A = 6378137.0  # WGS84 semi-major axis (m)
F = 1 / 298.257223563  # WGS84 flattening
E2 = F * (2 - F)


def ecef(lat_deg, lon_deg, h):
    """WGS84 geodetic → Earth-centred Earth-fixed (m), from the ellipsoid's definition."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    N = A / math.sqrt(1 - E2 * math.sin(lat) ** 2)
    return np.array(
        [
            (N + h) * math.cos(lat) * math.cos(lon),
            (N + h) * math.cos(lat) * math.sin(lon),
            (N * (1 - E2) + h) * math.sin(lat),
        ]
    )


def enu_reference(point, origin):
    """ENU of ``point`` at ``origin``: the ECEF difference in the east, north, up axes."""
    lat, lon = math.radians(origin[0]), math.radians(origin[1])
    east = [-math.sin(lon), math.cos(lon), 0.0]
    north = [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)]
    up = [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)]
    return np.array([east, north, up]) @ (ecef(*point) - ecef(*origin))


def test_closed_forms_on_the_equator():
    o = GeodeticPoint(0.0, 0.0, 0.0)
    dl = math.radians(0.01)
    np.testing.assert_allclose(
        geodetic_to_enu(0.0, 0.01, 0.0, o), [A * math.sin(dl), 0.0, A * (math.cos(dl) - 1)], atol=1e-6
    )
    # straight up: the altitude difference, exactly
    np.testing.assert_allclose(geodetic_to_enu(0.0, 0.0, 123.0, o), [0, 0, 123.0], atol=1e-9)
    # 1 mdeg of latitude on the equator: the meridian radius of curvature a(1 − e²) times the angle
    assert geodetic_to_enu(0.001, 0.0, 0.0, o)[1] == pytest.approx(A * (1 - E2) * math.radians(0.001), rel=1e-9)


@settings(max_examples=50, deadline=None)
@given(
    lat0=st.floats(-80, 80),
    lon0=st.floats(-179, 179),
    h0=st.floats(-100, 3000),
    dlat=st.floats(-0.05, 0.05),
    dlon=st.floats(-0.05, 0.05),
    dh=st.floats(-200, 200),
)
def test_against_the_ecef_definition_and_back(lat0, lon0, h0, dlat, dlon, dh):
    origin = GeodeticPoint(lat0, lon0, h0)
    point = (lat0 + dlat, lon0 + dlon, h0 + dh)
    enu = geodetic_to_enu(*point, origin)
    np.testing.assert_allclose(enu, enu_reference(point, origin), atol=1e-6)
    np.testing.assert_allclose(enu_to_geodetic(enu, origin), point, atol=1e-8)


def test_vectorized_and_the_husky_origin():
    o = GeodeticPoint(42.375812, -71.14739466666667, 7.3)
    lat = np.array([42.375812, 42.376, 42.3755])
    lon = np.array([-71.14739466666667, -71.147, -71.148])
    alt = np.array([7.3, 8.0, 6.0])
    enu = geodetic_to_enu(lat, lon, alt, o)
    assert enu.shape == (3, 3)
    np.testing.assert_allclose(enu[0], 0.0, atol=1e-9)
    for i in range(3):
        np.testing.assert_allclose(enu[i], enu_reference((lat[i], lon[i], alt[i]), o), atol=1e-6)


def test_origin_policy():
    first = LocalEnu()
    assert first.origin is None
    z = first.to_enu([10.0, 10.001], [20.0, 20.0], [5.0, 5.0])
    assert first.origin == (10.0, 20.0, 5.0)
    np.testing.assert_allclose(z[0], 0.0, atol=1e-9)
    later = first.to_enu(10.0, 20.0, 6.0)  # the origin stays the first fix
    np.testing.assert_allclose(later, [0, 0, 1.0], atol=1e-9)
    given_origin = LocalEnu((10.0, 20.0, 0.0))
    np.testing.assert_allclose(given_origin.to_enu(10.0, 20.0, 5.0), [0, 0, 5.0], atol=1e-9)
    with pytest.raises(ReadError, match="ENU origin"):
        LocalEnu((95.0, 0.0, 0.0))
    with pytest.raises(ReadError, match="not a position on Earth"):
        geodetic_to_enu(float("nan"), 0.0, 0.0, GeodeticPoint(0, 0, 0))
