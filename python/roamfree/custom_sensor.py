"""Logical sensors defined in Python: an error function in NumPy, its parameters and its order.

The core's abstract sensor predicts the sensor frame's state from the robot poses and the
sensor's placement (displacement, misalignment), exactly as for the built-in sensors; the
function compares that state with the reading::

    def beacon_range(state, parameters, z):
        # state.position (3,), state.orientation (4,) w x y z, state.velocity, ...; parameters by suffix
        return [np.linalg.norm(parameters["beacon"] - state.position) - z[0]]

    RANGE = rf.CustomSensorType(
        "RANGE_TO_BEACON", beacon_range, reading_dims=[1], order="POSE",
        parameters=[rf.CustomParameter("beacon", dim=3, typical=[0, 0, 0], doc="beacon position in W (m)")],
    )
    RF.add_sensor("UWB", type=RANGE)

Its readings go through the same graph management as every sensor (attachment, waiting,
gating, robust kernels, marginalization in a fixed-lag window), and its Jacobians are central
finite differences through ⊞ (``crates/roamfree-core/src/sensors/numeric.rs``). The error has
one component per reading value (a custom reading holds no quaternion), ``e = ẑ − z`` by the
library's convention; its covariance is the reading's.

Cost: one linearization calls the function ``1 + 2 k`` times, k the free tangent dimensions
the reading touches (6 per pose, plus its free parameters): about 40 µs per call, 500 µs per
linearization of a position reading, against well under a microsecond for the built-in
``ABSOLUTE_POSITION`` (``bench/custom_sensor.py``, numbers in ``bench/RESULTS.md``). Use it to
try a model; write it in Rust (``docs/adding-a-sensor.md``) when it is settled.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

ORDERS = ("POSE", "VELOCITY", "ACCELERATION", "RELATIVE")


class SensorState(NamedTuple):
    """The sensor frame's kinematic state the core predicts (world frame W, sensor frame S)."""

    #: sensor origin in W (m)
    position: np.ndarray
    #: orientation of S in W, unit quaternion (w, x, y, z)
    orientation: np.ndarray
    #: velocity of S in its own axes (m/s); zero below order VELOCITY
    velocity: np.ndarray
    #: angular velocity of S in its own axes (rad/s)
    angular_velocity: np.ndarray
    #: acceleration of S in its own axes (m/s², gravity not included); zero below ACCELERATION
    acceleration: np.ndarray
    angular_acceleration: np.ndarray


@dataclass(frozen=True)
class CustomParameter:
    """A calibration parameter of a custom sensor, named ``<sensor>_<suffix>``."""

    suffix: str
    #: ``EUCLIDEAN`` (``dim`` values) or ``QUATERNION`` (w, x, y, z)
    domain: str = "EUCLIDEAN"
    dim: int = 1
    #: the value it keeps (fixed) until added; ``None``: it must be added before the readings
    nominal: Sequence[float] | None = None
    #: a typical value (documentation and checks); defaults to the nominal, or zeros / identity
    typical: Sequence[float] | None = None
    doc: str = ""

    def as_tuple(self) -> tuple:
        if self.domain not in ("EUCLIDEAN", "QUATERNION"):
            raise ValueError(f"parameter '{self.suffix}': domain must be EUCLIDEAN or QUATERNION, got {self.domain!r}")
        dim = 4 if self.domain == "QUATERNION" else self.dim
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"parameter '{self.suffix}': dim must be a positive integer, got {self.dim!r}")
        default = [1.0, 0.0, 0.0, 0.0] if self.domain == "QUATERNION" else [0.0] * dim
        typical = self.typical if self.typical is not None else (self.nominal if self.nominal is not None else default)
        nominal = None if self.nominal is None else [float(v) for v in self.nominal]
        return (self.suffix, self.domain, dim, nominal, [float(v) for v in typical], self.doc)


@dataclass
class CustomSensorType:
    """A logical sensor type whose error function ``error(state, parameters, z)`` is Python.

    ``state`` is a :class:`SensorState` (and, for ``order="RELATIVE"``, ``error`` receives
    ``(previous_state, state, parameters, z)``), ``parameters`` a dict from suffix to array,
    ``z`` the reading; it returns ``len(z)`` error values ``ẑ − z``. ``order`` is ``POSE`` (the
    nearest pose), ``VELOCITY`` (the two poses around the reading), ``ACCELERATION`` (three) or
    ``RELATIVE`` (the poses of the previous and of this reading).
    """

    name: str
    error: Callable
    reading_dims: Sequence[int] = (1,)
    order: str = "POSE"
    parameters: Sequence[CustomParameter] = ()
    summary: str = ""
    #: the last exception the error function raised (the solver sees a non-finite residual)
    last_error: BaseException | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"a custom sensor type's name must be an identifier, got {self.name!r}")
        if not callable(self.error):
            raise TypeError(f"sensor type '{self.name}': error must be callable, got {type(self.error).__name__}")
        if self.order not in ORDERS:
            raise ValueError(f"sensor type '{self.name}': order must be one of {ORDERS}, got {self.order!r}")
        dims = list(self.reading_dims)
        if not dims or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in dims):
            raise ValueError(f"sensor type '{self.name}': reading_dims must be positive integers, got {dims!r}")
        self.reading_dims = tuple(dims)
        self.parameters = tuple(self.parameters)

    @property
    def value(self) -> str:
        """Its name, as a :class:`SensorType` member's value."""
        return self.name

    def covariance_dim(self, z_len: int) -> int:
        return z_len

    def _call(self, state, previous, values, z):
        """The core's callback: adapt the arrays, call the user's function, keep its exception."""
        try:
            params = {p.suffix: v for p, v in zip(self.parameters, values)}
            current = SensorState(*state)
            if self.order == "RELATIVE":
                out = self.error(SensorState(*previous), current, params, z)
            else:
                out = self.error(current, params, z)
            e = np.asarray(out, dtype=float).ravel()
            if e.shape[0] != z.shape[0]:
                raise ValueError(f"error function returned {e.shape[0]} values for a reading of {z.shape[0]}")
            return [v if math.isfinite(v) else math.nan for v in e.tolist()]
        except Exception as exc:  # noqa: BLE001 - any failure of user code becomes a non-finite residual
            self.last_error = exc
            return None

    def _register(self, core) -> None:
        core.register_sensor_type(
            self.name,
            self.summary or f"custom sensor {self.name} (Python)",
            list(self.reading_dims),
            self.order,
            [p.as_tuple() for p in self.parameters],
            self._call,
        )
