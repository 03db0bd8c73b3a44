"""The configuration of one calibration parameter: initial value, fixed flag, time dependency,
prior, and what the calibration wrote back (its 1σ).

Forms (docs/configuration.md):

* a bare value (``0.159``, ``[0, -0.3, 0.52]``) is a **known** value, held fixed;
* a mapping ``{value: …, fixed: false, time: …, prior: …, tolerance: …}`` is estimated
  unless ``fixed: true``. ``value`` may also be ``first_sight`` (a feature's position,
  initialized from the pose and the reading at its first sighting) or, for a sensor with
  ``one_per``, a mapping from the feature's key to its value. ``sigma`` is written by
  ``roamfree calibrate`` beside the estimate (the marginal 1σ, per tangent axis) and ignored
  on input.

Misalignments (``q_OS``) have their own form (:class:`Misalignment`): ``[roll, pitch, yaw]`` in
degrees (R = Rz(yaw) Ry(pitch) Rx(roll), as ``FusionProblem.set_sensor_misalignment`` takes
them) or a quaternion ``[w, x, y, z]``, bare (fixed) or as a mapping with ``rpy_deg`` or
``quaternion``; their 1σ and priors are in degrees about the body axes of ``q ⊗ exp(δθ)``.
"""

from __future__ import annotations

import math
from typing import Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, field_validator, model_validator

from ..api import ProcessModel, TimeDependency

FIRST_SIGHT = "first_sight"

Number = float
Vector = Union[float, list[float]]
Matrix = list[list[float]]


class Model(BaseModel):
    """Every configuration object: unknown fields are errors that list the known ones."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    @model_validator(mode="before")
    @classmethod
    def _known_fields(cls, data):
        if isinstance(data, dict):
            known = set(cls.model_fields) | {f.alias for f in cls.model_fields.values() if f.alias}
            unknown = [k for k in data if k not in known]
            if unknown:
                names = ", ".join(sorted(f.alias or n for n, f in cls.model_fields.items()))
                raise ValueError(f"unknown field '{unknown[0]}' (expected one of: {names})")
        return data


def as_array(value) -> np.ndarray:
    return np.atleast_1d(np.asarray(value, dtype=float))


def _finite(values, what: str):
    a = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite numbers, got {values}")


class TimeConfig(Model):
    """How a parameter varies over the run (``FusionProblem.add_parameter``'s ``time`` and
    process model)."""

    dependency: TimeDependency = TimeDependency.CONSTANT
    #: LIMITED_BANDWIDTH: samples at 2·bandwidth Hz, Lanczos kernel of size ``a``
    bandwidth: PositiveFloat | None = None
    a: int = Field(3, ge=1)
    #: LINEAR_INTERPOLATION: one sample every ``spacing`` seconds
    spacing: PositiveFloat | None = None
    process: ProcessModel = ProcessModel.NONE
    #: tangent-space covariance (variances or matrix); per second for a random walk
    process_cov: list[float] | Matrix | None = None
    tau: PositiveFloat | None = None

    @model_validator(mode="after")
    def _complete(self):
        d = self.dependency
        if d == TimeDependency.LIMITED_BANDWIDTH and self.bandwidth is None:
            raise ValueError("LIMITED_BANDWIDTH needs bandwidth (Hz)")
        if d == TimeDependency.LINEAR_INTERPOLATION and self.spacing is None:
            raise ValueError("LINEAR_INTERPOLATION needs spacing (s)")
        if d == TimeDependency.CONSTANT and self.process != ProcessModel.NONE:
            raise ValueError("a process model needs a time-varying parameter (dependency)")
        if self.process != ProcessModel.NONE and self.process_cov is None:
            raise ValueError(f"process {self.process.value} needs process_cov")
        if self.process == ProcessModel.GAUSS_MARKOV and self.tau is None:
            raise ValueError("GAUSS_MARKOV needs tau (s)")
        return self


class Prior(Model):
    """A Gaussian prior: ``value`` (default: the initial value) with ``std`` (per tangent axis)
    or ``cov`` (tangent covariance); for a misalignment, ``std_deg`` in degrees."""

    value: Vector | None = None
    std: Vector | None = None
    std_deg: Vector | None = None
    cov: Matrix | None = None

    @model_validator(mode="after")
    def _one_spread(self):
        given = [k for k in ("std", "std_deg", "cov") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"a prior needs exactly one of std, std_deg, cov (got {', '.join(given) or 'none'})")
        for k in given:
            v = np.asarray(getattr(self, k), dtype=float)
            if k != "cov" and (not np.all(np.isfinite(v)) or np.any(v <= 0)):
                raise ValueError(f"prior {k} must be positive, got {getattr(self, k)}")
        return self

    def covariance(self, dim: int) -> np.ndarray:
        if self.cov is not None:
            c = np.asarray(self.cov, dtype=float)
            if c.shape != (dim, dim):
                raise ValueError(f"prior cov must be {dim}×{dim}, got {c.shape}")
            return c
        std = as_array(self.std if self.std is not None else np.radians(as_array(self.std_deg)))
        if std.shape[0] == 1:
            std = np.repeat(std, dim)
        if std.shape[0] != dim:
            raise ValueError(f"prior std needs {dim} values (one per tangent axis), got {std.shape[0]}")
        return np.diag(std**2)


class Parameter(Model):
    """One calibration parameter (module comment)."""

    value: Vector | Literal["first_sight"] | dict[int | str, Vector]
    fixed: bool = False
    time: TimeConfig | None = None
    prior: Prior | None = None
    #: observability check: a 1σ above this (per component, or one for all) is "not determined"
    tolerance: PositiveFloat | list[PositiveFloat] | None = None
    #: written by ``roamfree calibrate``: the estimate's 1σ per tangent axis (ignored on input)
    sigma: Vector | dict[int | str, Vector | None] | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_value(cls, data):
        if not isinstance(data, dict):
            return {"value": data, "fixed": True}
        return data

    @field_validator("value", mode="before")
    @classmethod
    def _value_form(cls, v):
        def number(x):
            return isinstance(x, (int, float)) and not isinstance(x, bool)

        def vector(x):
            return number(x) or (isinstance(x, list) and len(x) > 0 and all(number(e) for e in x))

        if vector(v) or v == FIRST_SIGHT or (isinstance(v, dict) and v and all(vector(e) for e in v.values())):
            return v
        raise ValueError(
            f"expected a number, a list of numbers, 'first_sight', or a mapping from feature key to value; got {v!r}"
        )

    @model_validator(mode="after")
    def _finite_values(self):
        if isinstance(self.value, dict):
            for key, v in self.value.items():
                _finite(v, f"value of '{key}'")
        elif self.value != FIRST_SIGHT:
            _finite(self.value, "value")
        return self

    @property
    def per_key(self) -> bool:
        return isinstance(self.value, dict)

    def initial(self, key=None) -> np.ndarray | str:
        """The initial value (for ``key`` if per feature), or ``'first_sight'``."""
        if isinstance(self.value, dict):
            for k in (key, str(key)):
                if k in self.value:
                    return as_array(self.value[k])
            try:
                return as_array(self.value[int(key)])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"no value for '{key}' (values are given for {list(self.value)})") from None
        return self.value if self.value == FIRST_SIGHT else as_array(self.value)


class Misalignment(Model):
    """Orientation ``q_OS`` of a sensor frame in the robot frame (module comment)."""

    rpy_deg: list[float] | None = None
    quaternion: list[float] | None = None
    fixed: bool = False
    prior: Prior | None = None
    #: observability check, degrees (one for all axes, or per axis)
    tolerance_deg: PositiveFloat | list[PositiveFloat] | None = None
    #: written by ``roamfree calibrate``: 1σ about the body axes, degrees
    sigma_deg: list[float] | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_value(cls, data):
        if isinstance(data, (list, tuple)):
            if len(data) == 3:
                return {"rpy_deg": list(data), "fixed": True}
            if len(data) == 4:
                return {"quaternion": list(data), "fixed": True}
            raise ValueError(
                f"expected [roll, pitch, yaw] in degrees or a quaternion [w, x, y, z], got {len(data)} values"
            )
        return data

    @model_validator(mode="after")
    def _one_form(self):
        if (self.rpy_deg is None) == (self.quaternion is None):
            raise ValueError("give exactly one of rpy_deg ([roll, pitch, yaw], degrees) or quaternion ([w, x, y, z])")
        if self.rpy_deg is not None and len(self.rpy_deg) != 3:
            raise ValueError(f"rpy_deg needs 3 values [roll, pitch, yaw], got {len(self.rpy_deg)}")
        if self.quaternion is not None:
            q = np.asarray(self.quaternion, dtype=float)
            if q.shape != (4,) or not np.all(np.isfinite(q)):
                raise ValueError(f"quaternion needs 4 finite values [w, x, y, z], got {self.quaternion}")
            if abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
                raise ValueError(f"quaternion [w, x, y, z] must have unit norm, got norm {np.linalg.norm(q):.6g}")
        else:
            _finite(self.rpy_deg, "rpy_deg")
        return self

    def quaternion_wxyz(self) -> np.ndarray:
        from ..api import rpy_degrees_to_quaternion

        if self.quaternion is not None:
            q = np.asarray(self.quaternion, dtype=float)
            return q / np.linalg.norm(q)
        return rpy_degrees_to_quaternion(*self.rpy_deg)


def quaternion_to_rpy_degrees(q) -> list[float]:
    """[roll, pitch, yaw] in degrees of R = Rz(yaw) Ry(pitch) Rx(roll) for a quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [math.degrees(roll), math.degrees(pitch), math.degrees(yaw)]
