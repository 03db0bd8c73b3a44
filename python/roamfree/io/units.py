"""Units a data file may state, and their factor to SI (value_SI = factor · value).

roamfree works in SI units and radians (docs/sensors.md). A CSV column in other units names
them (``deg/s``, ``mm``, ``uT``, ``g``) and is scaled on reading; its variances are scaled by
the square of the factor. Only multiplicative units are listed: no unit here has an offset
(no °C), so scaling commutes with covariance propagation (Σ_SI = D Σ D, D = diag(factors)).
"""

from __future__ import annotations

import math

from .errors import ReadError

_G = 9.80665  # standard gravity (m/s²), the definition of the unit g

#: unit name → factor to the SI unit of its quantity
FACTORS: dict[str, float] = {
    # dimensionless (quaternion components, gains, counts)
    "": 1.0,
    "1": 1.0,
    # length
    "m": 1.0,
    "km": 1e3,
    "cm": 1e-2,
    "mm": 1e-3,
    "ft": 0.3048,
    # angle
    "rad": 1.0,
    "mrad": 1e-3,
    "deg": math.pi / 180.0,
    # time
    "s": 1.0,
    "ms": 1e-3,
    "us": 1e-6,
    "ns": 1e-9,
    # speed
    "m/s": 1.0,
    "cm/s": 1e-2,
    "mm/s": 1e-3,
    "km/h": 1.0 / 3.6,
    # angular rate
    "rad/s": 1.0,
    "deg/s": math.pi / 180.0,
    "rpm": 2.0 * math.pi / 60.0,
    # acceleration
    "m/s^2": 1.0,
    "m/s2": 1.0,
    "g": _G,
    "mg": 1e-3 * _G,
    # magnetic flux density
    "T": 1.0,
    "mT": 1e-3,
    "uT": 1e-6,
    "nT": 1e-9,
    "G": 1e-4,
    "mG": 1e-7,
}


def factor(unit: str, what: str = "") -> float:
    """The factor to SI of ``unit`` (``µ`` may be written ``u``); :class:`ReadError` if unknown."""
    key = str(unit).strip().replace("µ", "u").replace("μ", "u")
    try:
        return FACTORS[key]
    except KeyError:
        raise ReadError(
            f"{what + ': ' if what else ''}unknown unit {unit!r} (known: {', '.join(sorted(k for k in FACTORS if k))})"
        ) from None
