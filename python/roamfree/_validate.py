"""Argument checks at the Python boundary: every value a user passes is taken as what it is, or
refused with a ``ValueError`` that names the argument and says what was expected.

The rules, the same for every call of :class:`roamfree.FusionProblem`:

* a **number** is an ``int`` or a ``float`` (Python or numpy); a ``bool`` is not a number (``True``
  as a window length would be one second) and neither is a numeric string (``"1.0"``);
* an **integer** is an ``int`` (Python or numpy): ``2.5`` is not truncated to 2, ``3.0`` is not
  taken for 3; its range is checked here, since a huge one would not fit the core's unsigned size;
* a **flag** is a ``bool`` (or ``numpy.bool_``): ``fixed="no"`` is not true;
* a **name** is a ``str``;
* a **vector** is a flat sequence or array of numbers (no strings, booleans or ragged rows), a
  **covariance** an n×n matrix or n positive variances.

Finiteness and ranges of values (t ≥ t0, the bandwidth of a parameter, a covariance positive
definite, …) are checked by the core, whose errors name the field too; this module only checks
what the conversion to the core's types would otherwise hide or lose.

The hot path (``add_measurement``) calls :func:`vector` and :func:`covariance` with ``what``
given lazily (a callable), so that no error message is formatted for a good reading, and both
take a float64 ``numpy`` array as it is.
"""

from __future__ import annotations

import numbers
from typing import Callable, Union

import numpy as np

#: the name of an argument, or a function that makes it (called only to report an error)
What = Union[str, Callable[[], str]]


def _say(what: What) -> str:
    return what if isinstance(what, str) else what()


def real(value, what: What) -> float:
    """``value`` as a float: an int or a float (Python or numpy), not a bool or a string."""
    if type(value) is float:
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        try:
            return float(value)
        except (OverflowError, TypeError, ValueError):
            raise ValueError(f"{_say(what)} is not a number that fits a float: {_describe(value)}") from None
    raise ValueError(f"{_say(what)} is not a number (an int or a float): {_describe(value)}")


def optional_real(value, what: What) -> float | None:
    return None if value is None else real(value, what)


def integer(value, what: What, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi]``: an int (Python or numpy), not a bool or a float."""
    expected = f"an integer from {lo} to {hi}"
    if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        v = int(value)
        if lo <= v <= hi:
            return v
        raise ValueError(f"{_say(what)} must be {expected}, got {v}")
    raise ValueError(f"{_say(what)} must be {expected}, got {_describe(value)}")


def flag(value, what: What) -> bool:
    """``value`` as a bool: ``True``/``False`` (or numpy's), not 0, 1 or a string."""
    if value is True or value is False:
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    raise ValueError(f"{_say(what)} must be True or False, got {_describe(value)}")


def name(value, what: What) -> str:
    """``value`` as a name: a ``str``."""
    if isinstance(value, str):
        return value
    raise ValueError(f"{_say(what)} must be a string, got {_describe(value)}")


def vector(value, what: What) -> np.ndarray:
    """``value`` as a flat contiguous float64 array (a scalar is one value)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == 1 and value.flags.c_contiguous:
        return value
    v = _numbers(value, what, "a flat sequence of numbers")
    if v.ndim == 0:
        v = v.reshape(1)
    if v.ndim != 1:
        raise ValueError(f"{_say(what)}: expected a flat sequence of numbers, got shape {v.shape}")
    return np.ascontiguousarray(v)


def covariance(value, n: int, what: What) -> np.ndarray:
    """``value`` as an n×n float64 matrix: given as one, or as n variances (its diagonal).

    Symmetry and positive definiteness are the core's to check (it factors the matrix anyway);
    variances are checked here, since their diagonal matrix would hide which one was bad.
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (n, n):
        return value if value.flags.c_contiguous else np.ascontiguousarray(value)
    expected = f"an {n}x{n} matrix or {n} variances"
    c = _numbers(value, what, expected)
    if c.ndim == 0:
        raise ValueError(f"{_say(what)}: expected {expected}, got a scalar")
    if c.ndim == 1:
        if c.shape[0] != n:
            raise ValueError(f"{_say(what)}: expected {n} variances, got {c.shape[0]}")
        if np.any(~np.isfinite(c)) or np.any(c <= 0):
            raise ValueError(f"{_say(what)}: variances must be finite and positive, got {c.tolist()}")
        return np.diag(c)
    if c.ndim != 2:
        raise ValueError(f"{_say(what)}: expected {expected}, got shape {c.shape}")
    return np.ascontiguousarray(c)


def _numbers(value, what: What, expected: str) -> np.ndarray:
    """An array of the numbers in ``value``, refusing strings, booleans and other objects that
    numpy would silently turn into floats (``"1"`` → 1.0, ``True`` → 1.0)."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{_say(what)}: expected {expected}, got the string {value!r}")
    bad = _not_a_number(value)
    if bad is not None:
        raise ValueError(f"{_say(what)}: expected {expected}; {bad[0]!r} is not a number")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{_say(what)}: expected {expected} ({e})") from None
    if a.dtype.kind not in "fiu":
        kind = {"b": "booleans", "U": "strings", "S": "strings", "c": "complex numbers"}.get(
            a.dtype.kind, "values that are not numbers (or integers too large for a float)"
        )
        raise ValueError(f"{_say(what)}: expected {expected}, got {kind}")
    return a.astype(np.float64, copy=False)


_NOT_NUMBERS = (bool, np.bool_, str, bytes)


def _not_a_number(value, depth: int = 2) -> tuple[object] | None:
    """The first boolean or string in a list or tuple (or in its rows), as a 1-tuple."""
    if not isinstance(value, (list, tuple)):
        return None
    for v in value:
        if isinstance(v, _NOT_NUMBERS):
            return (v,)
        if depth > 1:
            inner = _not_a_number(v, depth - 1)
            if inner is not None:
                return inner
    return None


def _describe(value) -> str:
    """``value`` as a message shows it: its repr, and its type where the repr hides it."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    if isinstance(value, (str, bool, np.bool_)) or value is None:
        return text
    return f"{text} ({type(value).__name__})"
