"""Geodetic latitude, longitude, altitude → a local East-North-Up frame (the world frame W).

roamfree's world frame is a local tangent frame with z up (REP 105: ENU). A GNSS fix
(φ latitude, λ longitude in degrees, h altitude above the WGS84 ellipsoid in metres) becomes
the ENU position of the antenna relative to an *origin* (φ0, λ0, h0) through Earth-centred
Cartesian coordinates (pymap3d's ``geodetic2enu``, WGS84):

    p_ECEF = [(N + h) cos φ cos λ, (N + h) cos φ sin λ, (N (1 − e²) + h) sin φ],
    N = a / √(1 − e² sin² φ),
    p_ENU = R(φ0, λ0) (p_ECEF − p0_ECEF),

with the rows of R the east, north and up unit vectors at the origin. Exact, not a flat-Earth
approximation; over a robot's few kilometres the tangent frame at the origin and at the fix
differ by distance / 6371 km rad, so a fix's ENU covariance (``NavSatFix.position_covariance``
is ENU at the fix) is used as it is.

Origin policy: a given origin, or the first valid fix (:class:`LocalEnu` with ``origin=None``
fixes it on its first conversion). Keep the origin with the results: the ENU coordinates mean
nothing without it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pymap3d

from .errors import ReadError


class GeodeticPoint(NamedTuple):
    """WGS84 latitude and longitude (degrees) and ellipsoidal altitude (m)."""

    latitude: float
    longitude: float
    altitude: float


def _check_geodetic(lat, lon, what: str) -> None:
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    bad = ~np.isfinite(lat) | ~np.isfinite(lon) | (np.abs(lat) > 90.0) | (np.abs(lon) > 360.0)
    if np.any(bad):
        i = int(np.flatnonzero(np.ravel(bad))[0])
        raise ReadError(
            f"{what}: latitude/longitude {np.ravel(lat)[i]!r}, {np.ravel(lon)[i]!r} is not a position on Earth "
            "(degrees expected)"
        )


def geodetic_to_enu(lat, lon, alt, origin: GeodeticPoint) -> np.ndarray:
    """ENU coordinates (…, 3) in metres of points given in degrees and metres, relative to ``origin``."""
    _check_geodetic(lat, lon, "geodetic_to_enu")
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat, dtype=float),
        np.asarray(lon, dtype=float),
        np.asarray(alt, dtype=float),
        origin.latitude,
        origin.longitude,
        origin.altitude,
        deg=True,
    )
    return np.stack([np.asarray(e, dtype=float), np.asarray(n, dtype=float), np.asarray(u, dtype=float)], axis=-1)


def enu_to_geodetic(enu, origin: GeodeticPoint) -> np.ndarray:
    """The inverse of :func:`geodetic_to_enu`: (…, 3) latitude, longitude (deg), altitude (m)."""
    enu = np.asarray(enu, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[..., 0], enu[..., 1], enu[..., 2], origin.latitude, origin.longitude, origin.altitude, deg=True
    )
    return np.stack([np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), np.asarray(alt, dtype=float)], axis=-1)


class LocalEnu:
    """A local ENU frame whose origin is given, or taken from the first point converted.

    ``origin``: a :class:`GeodeticPoint` (or a (lat, lon, alt) triple), or ``None`` for the first
    fix. Several readers sharing one ``LocalEnu`` share one world frame.
    """

    def __init__(self, origin: GeodeticPoint | tuple[float, float, float] | None = None):
        if origin is not None:
            origin = GeodeticPoint(*(float(v) for v in origin))
            _check_geodetic(origin.latitude, origin.longitude, "ENU origin")
        self._origin = origin

    @property
    def origin(self) -> GeodeticPoint | None:
        """The origin, ``None`` until the first conversion when it is taken from the data."""
        return self._origin

    def to_enu(self, lat, lon, alt) -> np.ndarray:
        """ENU (…, 3) of points (degrees, metres); the first point becomes the origin if none is set."""
        if self._origin is None:
            first = (np.ravel(lat)[0], np.ravel(lon)[0], np.ravel(alt)[0])
            _check_geodetic(first[0], first[1], "ENU origin (first fix)")
            self._origin = GeodeticPoint(*(float(v) for v in first))
        return geodetic_to_enu(lat, lon, alt, self._origin)

    def __repr__(self) -> str:
        return f"LocalEnu(origin={self._origin!r})"
