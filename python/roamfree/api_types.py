"""The API's vocabulary: the sensor and parameter specifications read from the core's
registry, the enums of the Python API, and the result and statistics records the
:class:`~roamfree.api.FusionProblem` methods return. Conventions as in :mod:`roamfree.api`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from . import _core
from ._validate import real as _real


@dataclass(frozen=True)
class ParameterSpec:
    """A calibration parameter a sensor model reads (from the core's sensor registry)."""

    #: the parameter is named ``<sensor>_<suffix>`` (or ``<suffix>`` for a world parameter)
    suffix: str
    #: ``EUCLIDEAN``, ``QUATERNION`` or ``SE3``
    domain: str
    #: number of stored values
    dim: int
    #: the value it keeps (fixed) until added; ``None``: it must be added before the readings
    nominal: tuple[float, ...] | None
    #: a typical value, for documentation
    typical: tuple[float, ...]
    #: shared by every sensor that reads it (e.g. ``gravity``)
    world: bool
    doc: str
    #: if not added, set from the sensor's first reading (a feature's position seen once)
    from_first_reading: bool = False


@dataclass(frozen=True)
class SensorSpec:
    """What a sensor model is: its reading, order and calibration parameters."""

    name: str
    summary: str
    #: what a reading ``z`` holds, with units and frame
    reading: str
    #: the error function, in one line
    equation: str
    #: the lengths ``z`` may have (the first is the usual one)
    reading_dims: tuple[int, ...]
    #: ``POSE`` (order 0), ``VELOCITY`` (1), ``ACCELERATION`` (2) or ``RELATIVE``
    order: str
    #: whether it predicts motion (and so can be the master)
    kinematic: bool
    #: where a unit quaternion (w, x, y, z) starts in ``z``, if it holds one
    quaternion_at: int | None
    #: default standard deviations of the kinematic constraints its error adds
    constraint_std: tuple[float, ...]
    parameters: tuple[ParameterSpec, ...]


def _sensor_specs() -> dict[str, SensorSpec]:
    specs = {}
    for d in _core.sensor_types():
        parameters = tuple(
            ParameterSpec(
                p["suffix"],
                p["domain"],
                p["dim"],
                None if p["nominal"] is None else tuple(p["nominal"]),
                tuple(p["typical"]),
                p["world"],
                p["doc"],
                p["from_first_reading"],
            )
            for p in d["parameters"]
        )
        specs[d["name"]] = SensorSpec(
            d["name"],
            d["summary"],
            d["reading"],
            d["equation"],
            tuple(d["reading_dims"]),
            d["order"],
            d["kinematic"],
            d["quaternion_at"],
            tuple(d["constraint_std"]),
            parameters,
        )
    return specs


SENSOR_SPECS: dict[str, SensorSpec] = _sensor_specs()

#: The logical sensor types, one per model in the core's registry (``rf.SensorType.X.spec`` says
#: what it reads and which parameters it has; docs/sensors.md has the equations).
SensorType = enum.Enum("SensorType", {name: name for name in SENSOR_SPECS}, type=str, module=__name__)
SensorType.__doc__ = (
    "Logical sensor types (from the core's sensor registry). ``z`` is in the sensor frame unless stated."
)
SensorType.spec = property(lambda self: SENSOR_SPECS[self.value])  # type: ignore[attr-defined]

#: Why a valid reading was not used (stable names; ``rf.RejectReason.X.explanation`` says more).
_REASONS = dict(_core.reject_reasons())
RejectReason = enum.Enum("RejectReason", {name: name for name in _REASONS}, type=str, module=__name__)
RejectReason.__doc__ = "Why a valid reading was not used; the members are stable names."
RejectReason.explanation = property(lambda self: _REASONS[self.value])  # type: ignore[attr-defined]


class ParameterType(str, enum.Enum):
    """Domains of calibration parameters."""

    EUCLIDEAN_1D = "EUCLIDEAN_1D"
    EUCLIDEAN_2D = "EUCLIDEAN_2D"
    EUCLIDEAN_3D = "EUCLIDEAN_3D"
    #: any length, given by the value
    EUCLIDEAN_ND = "EUCLIDEAN_ND"
    #: unit quaternion (w, x, y, z)
    QUATERNION = "QUATERNION"
    #: 3x3 matrix, 9 values row-major (e.g. a distortion matrix)
    MATRIX_3D = "MATRIX_3D"
    #: pose [x, y, z, qw, qx, qy, qz]
    SE3 = "SE3"


_DOMAINS = {
    ParameterType.EUCLIDEAN_1D: ("EUCLIDEAN", 1),
    ParameterType.EUCLIDEAN_2D: ("EUCLIDEAN", 2),
    ParameterType.EUCLIDEAN_3D: ("EUCLIDEAN", 3),
    ParameterType.EUCLIDEAN_ND: ("EUCLIDEAN", None),
    ParameterType.QUATERNION: ("QUATERNION", None),
    ParameterType.MATRIX_3D: ("EUCLIDEAN", 9),
    ParameterType.SE3: ("SE3", None),
}


class TimeDependency(str, enum.Enum):
    """How a parameter changes with time (the paper's section 4.2)."""

    #: one value for the whole run
    CONSTANT = "CONSTANT"
    #: samples at 2*bandwidth Hz combined by the Lanczos kernel of size a
    LIMITED_BANDWIDTH = "LIMITED_BANDWIDTH"
    #: samples every `spacing` seconds, linearly interpolated
    LINEAR_INTERPOLATION = "LINEAR_INTERPOLATION"


class ProcessModel(str, enum.Enum):
    """What ties consecutive samples of a time-varying parameter together."""

    NONE = "NONE"
    #: increment covariance process_cov * spacing (process_cov per second, full matrix)
    RANDOM_WALK = "RANDOM_WALK"
    #: first order, time constant tau (s), stationary covariance process_cov, around the initial value
    GAUSS_MARKOV = "GAUSS_MARKOV"


class SolverMethod(str, enum.Enum):
    """The non-linear least-squares solvers (the paper's three, an incremental one, and Powell's dogleg)."""

    #: fixed cost per iteration, for online tracking
    GAUSS_NEWTON = "GAUSS_NEWTON"
    #: adaptive damping, rejected steps undone: for calibration from poor guesses
    LEVENBERG_MARQUARDT = "LEVENBERG_MARQUARDT"
    #: Powell's dogleg trust region: one sparse factorization per linearization, a refused step
    #: answered by a smaller region (no new factorization); an alternative to
    #: LEVENBERG_MARQUARDT for calibration from poor guesses
    DOGLEG = "DOGLEG"
    #: Gauss-Newton whose linear systems are solved by conjugate gradients preconditioned by the
    #: block-Jacobi of J^T J (each variable's diagonal block, inverted), starting from a zero
    #: step, to a relative residual of 1e-8 (:meth:`FusionProblem.set_pcg_options`); no sparse
    #: factorization. ``stats.cg_iterations`` counts the CG iterations.
    PCG = "PCG"
    #: Gauss-Newton that keeps each edge's linearization until one of its variables moves past
    #: the relinearization threshold (:meth:`FusionProblem.set_relinearization_threshold`, iSAM2's
    #: rule): an update linearizes only the new edges and those of what moved. It takes full
    #: steps and evaluates no non-linear cost (the costs in ``stats`` are its linear model's);
    #: ``stats.termination`` is ``"linearization_converged"`` when every estimate is within the
    #: threshold of its linearization point. For online tracking from a converged window.
    INCREMENTAL = "INCREMENTAL"


class RobustKernel(str, enum.Enum):
    """Robust kernels ρ(s) of a sensor's edges, s = squared Mahalanobis distance of the reading
    (its whitened residual), k its scale in standard deviations. Solved by iteratively reweighted
    least squares (each edge weighted by ρ'(s) at the linearization point)."""

    #: ρ(s) = s for s ≤ k², 2k√s − k² beyond: an outlier pulls no harder than a k-σ residual
    HUBER = "HUBER"
    #: ρ(s) = k² ln(1 + s/k²): a far outlier is all but ignored (non-convex)
    CAUCHY = "CAUCHY"


class MeasurementStatus(str, enum.Enum):
    ATTACHED = "ATTACHED"  #: an edge was added to the graph
    WAITING = "WAITING"  #: kept until the pose it needs exists, then attached
    REJECTED = "REJECTED"  #: not used; ``reason`` says why


#: What :meth:`FusionProblem.add_measurement` did with a reading (``status``, ``reason``,
#: ``pose_times``; compares equal to its :class:`MeasurementStatus`). Built by the core, so that
#: a reading costs the Python layer no object of its own.
MeasurementResult = _core.MeasurementResult


@dataclass(frozen=True)
class SolveStats:
    """Statistics of the last :meth:`FusionProblem.estimate` (costs are ½ Σ squared whitened residuals)."""

    method: str
    iterations: int
    rejected_steps: int
    initial_cost: float
    final_cost: float
    seconds: float
    termination: str
    edges: int
    free_variables: int
    tangent_dim: int
    symbolic_factorizations: int
    #: conjugate-gradient iterations summed over the linear solves (0 unless PCG)
    cg_iterations: int = 0
    #: Gauss-Newton steps that raised the cost and were replaced by damped ones
    damped_steps: int = 0
    #: INCREMENTAL: edges linearized by this estimate (the others reused their linearization)
    relinearized_edges: int = 0
    #: fixed lag: poses marginalized at the start of this estimate (the window's slide)
    marginalized_poses: int = 0
    #: fixed lag: the slide waited because the update before stopped at its iteration cap
    slide_postponed: bool = False
    #: fixed lag: poses were marginalized although the update before stopped at its iteration
    #: cap (the window had stretched to twice its length)
    marginalized_unconverged: bool = False
    #: fixed lag: poses out of the window waiting for a landmark they read to be determined
    deferred_poses: int = 0
    #: seconds spent in ``setup``, ``linearize`` (factor residuals and Jacobians), ``assembly``
    #: (scatter into the sparse system), ``factorize`` (linear solves) and ``cost`` (step checks)
    timings: dict = field(default_factory=dict)


def rpy_degrees_to_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll), angles in degrees."""
    angles = [_real(a, f"the {axis} angle (degrees)") for a, axis in zip((roll, pitch, yaw), ("roll", "pitch", "yaw"))]
    for a, axis in zip(angles, ("roll", "pitch", "yaw")):
        if not math.isfinite(a):
            raise ValueError(f"the {axis} angle (degrees) must be finite, got {a}")
    r, p, y = (math.radians(a) * 0.5 for a in angles)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


#: The core's limits on the sizes a user sets: name -> (lowest, highest).
LIMITS: dict[str, tuple] = dict(_core.limits())

#: A cap on PCG's iterations per linear solve: conjugate gradients end in n iterations in exact
#: arithmetic, so a cap above any n that fits in memory is never reached.
MAX_PCG_ITERATIONS = 10**9

#: The results that carry no pose times, by the binding's name for them ("WAITING" or the
#: stable name of a rejection's reason): one shared instance each (they are immutable).
_OUTCOMES = {
    "WAITING": MeasurementResult(MeasurementStatus.WAITING),
    **{m.value: MeasurementResult(MeasurementStatus.REJECTED, m) for m in RejectReason},
}

#: The status of an attached reading, as the core gives it to each result it builds.
_ATTACHED = MeasurementStatus.ATTACHED
_core._register_measurement_results(_ATTACHED, _OUTCOMES)


@dataclass(frozen=True, eq=False)
class SensorEdgeResiduals:
    """One sensor's edges at the current estimate (:meth:`FusionProblem.get_sensor_residuals`).

    ``t`` (M,) reading times; ``residuals`` (M, d) whitened residuals (a list of arrays if the
    edges differ in dimension); ``active`` (M,) in the cost; ``outlier`` (M,) taken out by
    consensus; ``weight`` (M,) robust-kernel weight ρ'(‖r‖²).
    """

    sensor: str
    t: np.ndarray
    residuals: np.ndarray | list
    active: np.ndarray
    outlier: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True, eq=False)
class JointParameterCovariance:
    """:meth:`FusionProblem.get_joint_parameter_covariance`: ``covariance[blocks[name],
    blocks[name]]`` is one parameter's marginal covariance, the off-diagonal blocks their
    cross-covariances."""

    names: list
    blocks: dict
    covariance: np.ndarray
    regularized: bool
    unconstrained: list


def _solver_method(solver) -> SolverMethod:
    try:
        return SolverMethod(solver)
    except ValueError:
        raise ValueError(f"solver: unknown method {solver!r}; one of {[m.value for m in SolverMethod]}") from None
