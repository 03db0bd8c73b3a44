"""The configuration of one sensor: its model, where its readings come from, its covariance,
placement, calibration parameters and outlier handling.

What a sensor type reads and which parameters it has come from the core's sensor registry
(``roamfree.api.SENSOR_SPECS``), never from a list here: the validator checks ``type``
against the registry, each key of ``parameters`` against the type's parameter suffixes (plus
``delay``, the latency every sensor may estimate), its value's length against the
parameter's dimension, and that the parameters without a nominal value are given. A sensor
model added to the core is configurable as soon as it is registered.

Sources (exactly one): a bag topic (``topic``, optionally the expected ``message`` type and
``stamp``), converted as docs/io.md says, or CSV columns (``file``, ``time``, ``z``, units,
time scale and offset, ``geodetic``, a row filter ``where``, a linear ``transform`` of the
columns into the reading). ``one_per: {column: …}`` makes one logical sensor per value of a
CSV column (one per landmark), all placed by this sensor's displacement and misalignment.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, PositiveFloat, Tag, model_validator

from ..api import SENSOR_SPECS, RobustKernel
from .parameters import FIRST_SIGHT, Matrix, Misalignment, Model, Parameter, as_array

#: the latency parameter ``<sensor>_delay`` (s) any sensor may estimate (exact timing)
DELAY = "delay"
#: sensor types whose parameters may be initialized at the feature's first sighting
FIRST_SIGHT_TYPES = ("FIXED_FEATURE_POSITION", "FIXED_FEATURE_POSE", "FIXED_FEATURE_RANGE_BEARING")

#: default robust-kernel scales (95 % efficiency on a 1-D Gaussian)
DEFAULT_KERNEL_SCALE = {RobustKernel.HUBER: 1.345, RobustKernel.CAUCHY: 2.385}


class BagSource(Model):
    """A topic of the log's ROS bag (docs/io.md: what each message becomes)."""

    topic: str
    #: the message type expected (``sensor_msgs/msg/Imu``); checked against the bag's
    message: str | None = None
    stamp: Literal["header", "receive"] = "header"
    #: JointState: the joints whose velocities form z, and a sign per joint
    joints: list[str] = Field(default_factory=list)
    joint_signs: list[float] | None = None


class CsvSource(Model):
    """Columns of a CSV file in the log folder (docs/io.md: CSV files)."""

    file: str
    time: str
    z: list[str] = Field(min_length=1)
    units: list[str] | None = None
    time_scale: PositiveFloat = 1.0
    time_offset: float = 0.0
    geodetic: bool = False
    delimiter: str = ","
    comment: str = "#"
    skip_invalid: bool = False
    #: keep the rows whose columns have these values (e.g. ``{valid: 1}``)
    where: dict[str, float | str] | None = None
    #: ``z = A · columns`` (a reading that is a linear map of the file's columns); the
    #: covariance of the columns becomes ``A Σ Aᵀ``
    transform: Matrix | None = None

    @model_validator(mode="after")
    def _transform_shape(self):
        if self.transform is not None:
            a = np.asarray(self.transform, dtype=float)
            if a.ndim != 2 or a.shape[1] != len(self.z) or not np.all(np.isfinite(a)):
                raise ValueError(f"transform must be a matrix with {len(self.z)} columns (one per z column)")
        return self


def _values(n: int) -> str:
    return "1 value" if n == 1 else f"{n} values"


def _article(word: str) -> str:
    return "an" if word[:1] in "AEIOU" else "a"


def _source_kind(data) -> str | None:
    if isinstance(data, dict):
        if "topic" in data:
            return "bag"
        if "file" in data:
            return "csv"
        return None
    return "bag" if isinstance(data, BagSource) else "csv" if isinstance(data, CsvSource) else None


Source = Annotated[
    Union[Annotated[BagSource, Tag("bag")], Annotated[CsvSource, Tag("csv")]],
    Discriminator(
        _source_kind,
        custom_error_type="source",
        custom_error_message="a source is a bag topic (topic: …) or CSV columns (file:, time:, z:)",
    ),
]


class Covariance(Model):
    """Where a reading's covariance comes from (roamfree's convention: z's units squared, a
    quaternion's 3 rotation axes).

    ``message: true``: the bag message's own (``value`` when it has none); ``value``: a
    constant (variances or matrix); CSV columns: ``variance_columns`` / ``std_columns`` /
    ``covariance_columns`` (m·m, row-major) with ``cov_units``; ``variance_scale``: multiply
    the variances axis by axis (e.g. ``[1, 1, 1e4]`` to all but ignore a GPS altitude).
    """

    message: bool = False
    value: list[float] | Matrix | None = None
    variance_columns: list[str] | None = None
    std_columns: list[str] | None = None
    covariance_columns: list[str] | None = None
    cov_units: list[str] | None = None
    variance_scale: PositiveFloat | list[PositiveFloat] | None = None

    @model_validator(mode="before")
    @classmethod
    def _short_forms(cls, data):
        if data == "message":
            return {"message": True}
        if isinstance(data, (list, tuple, int, float)):
            return {"value": data if isinstance(data, (list, tuple)) else [data]}
        return data

    @model_validator(mode="after")
    def _one_source(self):
        columns = [k for k in ("variance_columns", "std_columns", "covariance_columns") if getattr(self, k)]
        if len(columns) > 1 or (columns and (self.message or self.value is not None)):
            raise ValueError("give one covariance source: message, value, or one kind of columns")
        if not columns and not self.message and self.value is None:
            raise ValueError("no covariance given: 'message', a value, or CSV columns")
        if self.value is not None:
            v = np.asarray(self.value, dtype=float)
            if not np.all(np.isfinite(v)) or (v.ndim == 1 and np.any(v <= 0)):
                raise ValueError(f"covariance variances must be finite and positive, got {self.value}")
        return self

    def scale_matrix(self, m: int) -> np.ndarray | None:
        """``D`` with ``Σ ← D Σ D`` for ``variance_scale`` (None without one)."""
        if self.variance_scale is None:
            return None
        s = as_array(self.variance_scale)
        s = np.repeat(s, m) if s.shape[0] == 1 else s
        if s.shape[0] != m:
            raise ValueError(f"variance_scale needs {m} values, got {s.shape[0]}")
        return np.diag(np.sqrt(s))


class Robust(Model):
    """A robust kernel on the sensor's edges; ``k`` in standard deviations of the whitened
    residual (default 1.345 for HUBER, 2.385 for CAUCHY)."""

    kernel: RobustKernel
    k: PositiveFloat | None = None

    @model_validator(mode="before")
    @classmethod
    def _name_only(cls, data):
        return {"kernel": data} if isinstance(data, str) else data

    @property
    def scale(self) -> float:
        return DEFAULT_KERNEL_SCALE[self.kernel] if self.k is None else float(self.k)


class OnePer(Model):
    """One logical sensor per value of a CSV column (e.g. per landmark index), named by
    ``name`` (``{sensor}`` and ``{value}`` are replaced), placed by this sensor's geometry."""

    column: str
    #: the values to make sensors for (default: every value in the file)
    values: list[int | str] | None = None
    name: str = "{sensor}_{value}"


class Average(Model):
    """Average the readings over bins of ``period`` seconds (a high-rate IMU into the poses'
    rate, so that the model compares like with like and the problem is smaller): the mean
    reading, with covariance mean(Σ)/n. A bin ends at a multiple of the period (``end``: the
    reading covers the interval before it, as a velocity does) or is centred on one
    (``center``: as a pose or an acceleration is); by default the one the sensor's order wants."""

    period: PositiveFloat
    align: Literal["end", "center"] | None = None


class Sensor(Model):
    """One sensor (module comment)."""

    type: str
    master: bool = False
    enabled: bool = True
    source: Source | None = None
    covariance: Covariance | None = None
    displacement: Parameter | None = None
    misalignment: Misalignment | None = None
    parameters: dict[str, Parameter] = Field(default_factory=dict)
    #: use the displacement and misalignment of another sensor (one physical device)
    same_placement_as: str | None = None
    one_per: OnePer | None = None
    robust_kernel: Robust | None = None
    #: Mahalanobis gate (χ² value) on new readings
    gate: PositiveFloat | None = None
    #: consensus threshold (squared whitened residual per dimension)
    consensus: PositiveFloat | None = None
    timing: Literal["NEAREST", "INTERPOLATE"] = "NEAREST"
    constraint_std: list[PositiveFloat] | None = None
    #: average the readings over bins (:class:`Average`)
    average: Average | None = None
    #: added to every time stamp of this sensor (s): a known latency between sources
    time_offset: float = 0.0

    @model_validator(mode="after")
    def _against_the_registry(self):
        spec = SENSOR_SPECS.get(self.type)
        if spec is None:
            raise ValueError(f"unknown sensor type '{self.type}' (one of: {', '.join(SENSOR_SPECS)})")
        by_suffix = {p.suffix: p for p in spec.parameters}
        for suffix, p in self.parameters.items():
            if suffix == DELAY:
                if p.per_key or p.value == FIRST_SIGHT or as_array(p.value).shape[0] != 1:
                    raise ValueError("parameter 'delay' is one number of seconds")
                continue
            ps = by_suffix.get(suffix)
            if ps is None:
                known = ", ".join([*by_suffix, DELAY])
                raise ValueError(f"{_article(self.type)} {self.type} has no parameter '{suffix}' (it has: {known})")
            if p.value == FIRST_SIGHT:
                if self.type not in FIRST_SIGHT_TYPES:
                    raise ValueError(
                        f"parameter '{suffix}': first_sight is for features ({', '.join(FIRST_SIGHT_TYPES)})"
                    )
                continue
            values = p.value.values() if p.per_key else [p.value]
            if p.per_key and self.one_per is None:
                raise ValueError(f"parameter '{suffix}': values per key need one_per")
            for v in values:
                n = as_array(v).shape[0]
                if n != ps.dim:
                    raise ValueError(f"parameter '{suffix}' ({ps.doc}) needs {_values(ps.dim)}, got {n}")
        missing = [
            p
            for p in spec.parameters
            if p.nominal is None and not p.from_first_reading and p.suffix not in self.parameters
        ]
        if missing:
            p = missing[0]
            raise ValueError(
                f"{_article(self.type)} {self.type} needs parameter '{p.suffix}' ({p.doc}; e.g. {list(p.typical)}): it has no nominal value"
            )
        if self.displacement is not None:
            if self.displacement.per_key or self.displacement.value == FIRST_SIGHT:
                raise ValueError("displacement is one [x, y, z] (m)")
            if as_array(self.displacement.value).shape[0] != 3:
                raise ValueError("displacement needs 3 values [x, y, z] (m, robot frame)")
        if self.same_placement_as is not None and (self.displacement is not None or self.misalignment is not None):
            raise ValueError("same_placement_as takes the other sensor's placement: give no displacement/misalignment")
        if self.master and not spec.kinematic:
            kinematic = ", ".join(n for n, s in SENSOR_SPECS.items() if s.kinematic)
            raise ValueError(f"the master must be a kinematic sensor ({kinematic}), not {self.type}")
        if self.constraint_std is not None and len(self.constraint_std) != len(spec.constraint_std):
            raise ValueError(
                f"constraint_std needs {len(spec.constraint_std)} values for a {self.type}, got {len(self.constraint_std)}"
            )
        self._check_source(spec)
        if self.average is not None and spec.quaternion_at is not None:
            raise ValueError(f"average: readings of a {self.type} hold a quaternion, which is not averaged")
        return self

    @property
    def average_align(self) -> str:
        if self.average is None or self.average.align is not None:
            return None if self.average is None else self.average.align
        return "end" if self.spec.order == "VELOCITY" else "center"

    def _check_source(self, spec) -> None:
        csv = isinstance(self.source, CsvSource)
        bag = isinstance(self.source, BagSource)
        if self.one_per is not None and not csv:
            raise ValueError("one_per splits the rows of a CSV source: give a source with file:")
        if self.source is None:
            return
        if self.covariance is None:
            raise ValueError("a sensor with a source needs a covariance ('message', a value, or CSV columns)")
        c = self.covariance
        columns = c.variance_columns or c.std_columns or c.covariance_columns
        if csv and c.message:
            raise ValueError("covariance 'message' is for bag topics; a CSV source takes a value or columns")
        if bag and columns:
            raise ValueError("covariance columns are for CSV sources; a bag topic takes 'message' or a value")
        if csv:
            n_z = len(self.source.z) if self.source.transform is None else len(self.source.transform)
            if n_z not in spec.reading_dims:
                dims = " or ".join(str(d) for d in spec.reading_dims)
                raise ValueError(f"{_article(self.type)} {self.type} reading has {dims} values; the source gives {n_z}")

    @property
    def spec(self):
        return SENSOR_SPECS[self.type]
