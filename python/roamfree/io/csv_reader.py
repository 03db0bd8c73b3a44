"""Readings from a CSV file with a header row, by a column mapping (:class:`CsvSpec`).

The mapping says which column is the time stamp, which columns form ``z`` (in the order the
sensor type wants them, e.g. ``qw qx qy qz`` for a quaternion whatever the file's order), the
units of each, and where the covariance comes from: one constant matrix, per-row variances or
standard deviations, or per-row full matrices (m×m columns, row-major). Values are converted
to SI: ``z_SI = D z`` and ``Σ_SI = D Σ D`` with D the diagonal of unit factors
(:mod:`roamfree.io.units`).

Time: ``t = raw · time_scale + time_offset`` seconds, computed in decimal arithmetic from the
file's text, so that a nanosecond Unix stamp (19 digits) or an offset subtracted from a
seconds stamp loses nothing before the final rounding to float64.

``geodetic=True`` reads ``z`` = (latitude°, longitude°, altitude m) and converts it to the
local ENU position (:class:`roamfree.io.geodesy.LocalEnu`); the covariance is then in ENU (m²).

Rows come out sorted by time (stable); a row whose z or covariance is not a finite number is
an error naming the file, the line and the column, unless ``skip_invalid`` (then it is counted
in :attr:`ReadingSeries.skipped`).
"""

from __future__ import annotations

import csv
import decimal
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ReadError
from .geodesy import LocalEnu
from .readings import ReadingSeries
from .units import factor


@dataclass
class CsvSpec:
    """Where one sensor's readings are in a CSV file. Exactly one covariance source is given.

    ``path``: the file (first non-comment line: the column names). ``sensor``: the sensor's name
    in the problem. ``time``: the time column. ``z``: the columns of the reading, in order.
    ``units``: one per ``z`` column (:data:`roamfree.io.units.FACTORS`), SI if omitted.
    ``cov``: a constant covariance in SI units, an m×m matrix or m variances.
    ``variance_columns`` / ``std_columns``: m columns of per-row variances / standard deviations.
    ``covariance_columns``: m·m columns, a per-row m×m matrix row-major.
    ``cov_units``: the unit of each of the m axes of the covariance *columns* (variances in its
    square); by default the units of ``z`` when the covariance has as many axes as ``z``, else SI.
    A constant ``cov`` is always in SI units.
    ``time_scale``, ``time_offset``: ``t = raw · time_scale + time_offset`` (s).
    ``geodetic``: ``z`` is latitude, longitude (degrees), altitude (m), converted to local ENU.
    """

    path: str | Path
    sensor: str
    time: str
    z: Sequence[str]
    units: Sequence[str] | None = None
    cov: Sequence | np.ndarray | None = None
    variance_columns: Sequence[str] | None = None
    std_columns: Sequence[str] | None = None
    covariance_columns: Sequence[str] | None = None
    cov_units: Sequence[str] | None = None
    time_scale: float = 1.0
    time_offset: float = 0.0
    geodetic: bool = False
    delimiter: str = ","
    comment: str = "#"
    skip_invalid: bool = False


def read_csv(spec: CsvSpec, enu: LocalEnu | None = None) -> ReadingSeries:
    """Read ``spec``'s file into a :class:`ReadingSeries` (``enu``: the local frame for
    ``geodetic`` files; a new one with the first fix as origin if omitted)."""
    path = Path(spec.path)
    what = f"{path} (sensor '{spec.sensor}')"
    z_cols = list(spec.z)
    if not z_cols:
        raise ReadError(f"{what}: no z columns given")
    cov_source = _covariance_source(spec, what)
    header, rows = _read_table(path, spec, what)
    index = _column_index(header, path)

    def columns(names: Sequence[str]) -> list[int]:
        missing = [c for c in names if c not in index]
        if missing:
            raise ReadError(f"{path}: no column '{missing[0]}' (sensor '{spec.sensor}'; columns: {', '.join(header)})")
        return [index[c] for c in names]

    t_idx = columns([spec.time])[0]
    z_idx = columns(z_cols)
    if spec.geodetic:
        if len(z_cols) != 3:
            raise ReadError(f"{what}: geodetic z needs 3 columns (latitude, longitude, altitude), got {len(z_cols)}")
        if spec.units is not None and [u.strip() for u in spec.units] != ["deg", "deg", "m"]:
            raise ReadError(f"{what}: geodetic z is in deg, deg, m; got units {list(spec.units)}")
        z_factors = np.ones(3)
    else:
        z_factors = _factors(spec.units, len(z_cols), "units", what)

    t = _times(rows, t_idx, spec, path, header)
    z = _numbers(rows, z_idx, path, header) * z_factors
    kind, cov_names = cov_source
    m = _cov_dim(spec, kind, cov_names, what)
    if spec.cov_units is not None:
        cov_factors = _factors(spec.cov_units, m, "cov_units", what)
    elif m == len(z_cols) and not spec.geodetic:
        cov_factors = z_factors
    else:
        cov_factors = np.ones(m)
    D = np.outer(cov_factors, cov_factors)
    if kind == "constant":
        cov = _constant_covariance(spec.cov, m, what)  # SI already: it comes from the configuration
    else:
        values = _numbers(rows, columns(cov_names), path, header)
        if kind == "variance":
            cov = np.einsum("ni,ij->nij", values, np.eye(m))
        elif kind == "std":
            cov = np.einsum("ni,ij->nij", values**2, np.eye(m))
        else:
            cov = values.reshape(-1, m, m)
        cov = cov * D

    valid = np.isfinite(t) & np.all(np.isfinite(z), axis=1)
    if cov.ndim == 3:
        valid &= np.all(np.isfinite(cov), axis=(1, 2))
    skipped: dict[str, int] = {}
    if not np.all(valid):
        bad = int(np.flatnonzero(~valid)[0])
        if not spec.skip_invalid:
            raise ReadError(
                f"{path}: line {rows.line[bad]}: time, z or covariance is not a finite number (sensor "
                f"'{spec.sensor}'; set skip_invalid to skip such rows)"
            )
        skipped["not a finite number"] = int(np.count_nonzero(~valid))
        t, z = t[valid], z[valid]
        cov = cov[valid] if cov.ndim == 3 else cov
    if spec.geodetic and len(t):
        z = (enu if enu is not None else LocalEnu()).to_enu(z[:, 0], z[:, 1], z[:, 2])
    order = np.argsort(t, kind="stable")
    if np.any(order != np.arange(len(t))):
        t, z = t[order], z[order]
        cov = cov[order] if cov.ndim == 3 else cov
    return ReadingSeries(spec.sensor, t, np.ascontiguousarray(z), np.ascontiguousarray(cov), str(path), skipped)


# --- the table ------------------------------------------------------------------------------


class _Rows(list):
    """The data rows (lists of strings) and their line numbers in the file."""

    line: list[int]


def _read_table(path: Path, spec: CsvSpec, what: str) -> tuple[list[str], _Rows]:
    if not path.is_file():
        raise ReadError(f"{path}: no such file (sensor '{spec.sensor}')")
    rows = _Rows()
    rows.line = []
    header: list[str] | None = None
    try:
        with path.open(newline="") as f:
            for lineno, row in enumerate(csv.reader(f, delimiter=spec.delimiter), start=1):
                if not row or (spec.comment and row[0].lstrip().startswith(spec.comment)):
                    continue
                if header is None:
                    header = [c.strip() for c in row]
                    continue
                if len(row) != len(header):
                    raise ReadError(f"{path}: line {lineno} has {len(row)} fields, the header {len(header)}")
                rows.append(row)
                rows.line.append(lineno)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ReadError(f"{what}: cannot read it ({e})") from None
    if header is None:
        raise ReadError(f"{path}: empty file, no header row (sensor '{spec.sensor}')")
    return header, rows


def _column_index(header: list[str], path: Path) -> dict[str, int]:
    index: dict[str, int] = {}
    for i, name in enumerate(header):
        if name in index:
            raise ReadError(f"{path}: column '{name}' appears twice in the header")
        index[name] = i
    return index


def _numbers(rows: _Rows, idx: list[int], path: Path, header: list[str]) -> np.ndarray:
    text = np.array([[row[i] for i in idx] for row in rows], dtype=object).reshape(len(rows), len(idx))
    try:
        return text.astype(np.float64)
    except ValueError:
        for r, row in enumerate(rows):
            for i in idx:
                try:
                    float(row[i])
                except ValueError:
                    raise ReadError(
                        f"{path}: line {rows.line[r]}, column '{header[i]}': {row[i]!r} is not a number"
                    ) from None
        raise


def _times(rows: _Rows, idx: int, spec: CsvSpec, path: Path, header: list[str]) -> np.ndarray:
    scale = decimal.Decimal(repr(float(spec.time_scale)))
    offset = decimal.Decimal(repr(float(spec.time_offset)))
    out = np.empty(len(rows))
    with decimal.localcontext() as ctx:
        ctx.prec = 40  # exact for a 19-digit stamp times a 17-digit scale
        for r, row in enumerate(rows):
            try:
                out[r] = float(decimal.Decimal(row[idx].strip()) * scale + offset)
            except decimal.InvalidOperation:
                raise ReadError(
                    f"{path}: line {rows.line[r]}, column '{header[idx]}': {row[idx]!r} is not a time stamp"
                ) from None
    return out


# --- units and covariance -------------------------------------------------------------------


def _factors(units: Sequence[str] | None, n: int, name: str, what: str) -> np.ndarray:
    if units is None:
        return np.ones(n)
    if isinstance(units, str) or len(units) != n:
        raise ReadError(f"{what}: {name} needs {n} entries, one per axis, got {units!r}")
    return np.array([factor(u, what) for u in units])


def _covariance_source(spec: CsvSpec, what: str) -> tuple[str, list[str]]:
    given = [
        (kind, names)
        for kind, names in (
            ("constant", spec.cov),
            ("variance", spec.variance_columns),
            ("std", spec.std_columns),
            ("matrix", spec.covariance_columns),
        )
        if names is not None
    ]
    if len(given) != 1:
        raise ReadError(
            f"{what}: give exactly one of cov, variance_columns, std_columns, covariance_columns "
            f"({'none' if not given else ', '.join(k for k, _ in given)} given)"
        )
    kind, names = given[0]
    return kind, ([] if kind == "constant" else list(names))


def _cov_dim(spec: CsvSpec, kind: str, names: list[str], what: str) -> int:
    if kind == "constant":
        c = np.asarray(spec.cov, dtype=float)
        return int(c.shape[0]) if c.ndim in (1, 2) and c.size else 0
    if kind == "matrix":
        m = int(round(len(names) ** 0.5))
        if m * m != len(names) or m == 0:
            raise ReadError(f"{what}: covariance_columns must be m·m names (row-major), got {len(names)}")
        return m
    return len(names)


def _constant_covariance(cov, m: int, what: str) -> np.ndarray:
    c = np.asarray(cov, dtype=float)
    if c.ndim == 1 and c.size:
        if np.any(~np.isfinite(c)) or np.any(c <= 0):
            raise ReadError(f"{what}: cov variances must be finite and positive, got {c.tolist()}")
        return np.diag(c)
    if c.ndim == 2 and c.shape == (m, m) and np.all(np.isfinite(c)):
        return c
    raise ReadError(f"{what}: cov must be an m×m matrix or m variances, got shape {c.shape}")
