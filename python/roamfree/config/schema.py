"""The configuration file: solver settings for calibration and tracking, the initial pose, the
part of the log to use, the sensors, shared and world parameters, and what to score against.

:func:`read_config` reads and validates a YAML file into a :class:`RoamfreeConfig`; every fault
is a :class:`~roamfree.config.errors.ConfigError` whose one line names the file, the line, the
field path and what was expected. docs/configuration.md documents every field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, NonNegativeFloat, PositiveFloat, PositiveInt, ValidationError, model_validator

from ..api import SENSOR_SPECS, SolverMethod
from ..ros2.spec import NodeSpec
from .errors import ConfigError, from_validation_error
from .parameters import Model, Parameter
from .sensors import CsvSource, Sensor
from .yaml_io import read_yaml


class Pcg(Model):
    relative_tolerance: PositiveFloat = 1e-8
    max_iterations: PositiveInt | None = None


class Solver(Model):
    """How a run estimates: the solver, the window and the iteration budget.

    ``window``: fixed-lag length (s), ``null`` for batch (keep every pose). ``iterations``: per
    estimate. ``rate``: estimates per second of log time (tracking; a batch estimates at the
    end, and every ``1/rate`` s of log as it reads when ``rate`` is given).
    """

    method: SolverMethod
    window: PositiveFloat | None
    iterations: PositiveInt
    rate: PositiveFloat | None
    function_tolerance: PositiveFloat = 1e-12
    step_tolerance: PositiveFloat = 1e-12
    keep_history: bool = True
    max_time_gap: PositiveFloat | None = None
    pcg: Pcg | None = None
    #: INCREMENTAL: relinearize a variable's edges when it moves more than this (null: 0.01)
    relinearization_threshold: NonNegativeFloat | None = None


def _calibrate_defaults() -> Solver:
    return Solver(method=SolverMethod.LEVENBERG_MARQUARDT, window=None, iterations=100, rate=None)


def _track_defaults() -> Solver:
    return Solver(method=SolverMethod.GAUSS_NEWTON, window=10.0, iterations=5, rate=10.0)


class PartialSolver(Model):
    """A ``calibrate:`` or ``track:`` section: any :class:`Solver` field (``window: null`` is
    batch), the others keep their defaults."""

    method: SolverMethod | None = None
    window: PositiveFloat | None = None
    iterations: PositiveInt | None = None
    rate: PositiveFloat | None = None
    function_tolerance: PositiveFloat | None = None
    step_tolerance: PositiveFloat | None = None
    keep_history: bool | None = None
    max_time_gap: PositiveFloat | None = None
    pcg: Pcg | None = None
    relinearization_threshold: NonNegativeFloat | None = None

    def over(self, defaults: Solver) -> Solver:
        return defaults.model_copy(update={k: getattr(self, k) for k in self.model_fields_set})


class InitialPose(Model):
    """The first pose: given (``pose`` ``[x y z qw qx qy qz]``, or ``planar`` ``[x, y,
    heading_deg]``), or from the first reading of an absolute sensor (``from_sensor``), its
    heading then ``heading_deg`` or the course over ground once the robot has moved
    ``course_distance`` metres. Held fixed unless ``fixed: false``; ``std`` (6: position m,
    rotation rad) is then a prior on it. ``t0``: the first pose's time (default: just before the
    first master reading)."""

    pose: list[float] | None = Field(None, min_length=7, max_length=7)
    planar: list[float] | None = Field(None, min_length=3, max_length=3)
    from_sensor: str | None = None
    heading_deg: float | None = None
    course_distance: PositiveFloat = 3.0
    fixed: bool | None = None
    std: list[PositiveFloat] | None = Field(None, min_length=6, max_length=6)
    t0: float | None = None

    @model_validator(mode="after")
    def _one_form(self):
        given = [k for k in ("pose", "planar", "from_sensor") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give one of pose, planar, from_sensor (got {', '.join(given)})")
        if self.heading_deg is not None and self.from_sensor is None:
            raise ValueError("heading_deg goes with from_sensor (planar has its own heading)")
        if self.fixed is False and self.std is None:
            raise ValueError("a free initial pose needs std (6 values: position m, rotation rad) for its prior")
        return self

    @property
    def is_fixed(self) -> bool:
        return self.fixed if self.fixed is not None else self.from_sensor is None


class LogWindow(Model):
    """The part of the log to use: from ``start`` seconds after its first reading, for
    ``duration`` seconds (default: all)."""

    start: float = Field(0.0, ge=0.0)
    duration: PositiveFloat | None = None


class GroundTruth(Model):
    """A ground-truth trajectory in a CSV file of the log folder, in the estimate's world frame
    (for the report's error and the ATE): columns of position (``x``, ``y``, ``z``) and, for
    planar ground truth, ``heading`` (rad) or a quaternion (``quaternion``: 4 column names,
    w x y z)."""

    file: str
    time: str
    x: str
    y: str
    z: str | None = None
    heading: str | None = None
    quaternion: list[str] | None = Field(None, min_length=4, max_length=4)
    time_scale: PositiveFloat = 1.0
    time_offset: float = 0.0
    where: dict[str, float | str] | None = None
    #: how the estimate is aligned to it (None, se2, se3, sim3; docs/io.md)
    alignment: Literal["se2", "se3", "sim3"] | None = None


class ReferenceFeatures(Model):
    """Surveyed positions of the features a ``one_per`` sensor estimates (to score them): a CSV
    with a ``key`` column (the ``one_per`` column's values) and ``position`` columns."""

    sensor: str
    file: str
    key: str
    position: list[str] = Field(min_length=2, max_length=3)


class Observability(Model):
    """When an estimated parameter counts as *not determined* by the data (docs/configuration.md):
    its 1σ (or that of a combination of parameters) above its tolerance — the parameter's
    ``tolerance``, else ``length`` (m) for displacements and feature positions, ``angle_deg``
    for orientations, else ``relative`` × the size of its initial (or nominal, or typical) value."""

    relative: PositiveFloat = 0.1
    length: PositiveFloat = 0.05
    angle_deg: PositiveFloat = 5.0
    #: |correlation| above which two parameters are reported as determined only together
    correlation: float = Field(0.99, gt=0.0, lt=1.0)


class Share(Model):
    """Make parameter ``name`` denote the parameter ``same_as`` (``FusionProblem.share_parameter``)."""

    name: str
    same_as: str


class NodeOptions(Model):
    """The live ROS 2 node's own options (``roamfree-ros2 --config``; docs/ros2.md): where the
    pose is taken (``now``: predicted to the node's clock, ``newest``: the newest pose node),
    the frames and topics it publishes, the subscriptions' QoS, and where it writes the
    calibrated configuration at shutdown. Its rate and iterations are the ``track:`` section's."""

    # the defaults are the node's own (NodeSpec), so that a configuration and a Python spec agree
    publish_at: Literal["now", "newest"] = NodeSpec.publish_at
    world_frame: str = NodeSpec.world_frame
    base_frame: str = NodeSpec.base_frame
    tf_topic: str = NodeSpec.tf_topic
    odometry_topic: str = NodeSpec.odometry_topic
    parameters_topic: str = NodeSpec.parameters_topic
    counts_topic: str = NodeSpec.counts_topic
    publish_covariance: bool = NodeSpec.publish_covariance
    reliable: bool = NodeSpec.reliable
    qos_depth: PositiveInt = NodeSpec.qos_depth
    calibrated_path: str | None = None


class RoamfreeConfig(Model):
    """A whole configuration (module comment)."""

    name: str | None = None
    #: default log (bag, or folder of CSV files), relative to the configuration file
    log: str | None = None
    #: ENU origin of geodetic readings [latitude°, longitude°, altitude m]; default: the first fix
    enu_origin: list[float] | None = Field(None, min_length=3, max_length=3)
    #: largest time-stamp disorder (s) of a bag's storage order
    reorder_window: float = Field(2.0, ge=0.0)
    calibrate: PartialSolver = Field(default_factory=PartialSolver)
    track: PartialSolver = Field(default_factory=PartialSolver)
    initial_pose: InitialPose = Field(default_factory=lambda: InitialPose(pose=[0, 0, 0, 1, 0, 0, 0]))
    time: LogWindow = Field(default_factory=LogWindow)
    sensors: dict[str, Sensor] = Field(min_length=1)
    #: parameters by full name: world parameters (``gravity``), or any other
    parameters: dict[str, Parameter] = Field(default_factory=dict)
    shared_parameters: list[Share] = Field(default_factory=list)
    ground_truth: GroundTruth | None = None
    reference_features: ReferenceFeatures | None = None
    observability: Observability = Field(default_factory=Observability)
    node: NodeOptions = Field(default_factory=NodeOptions)

    @model_validator(mode="after")
    def _consistent(self):
        masters = [n for n, s in self.sensors.items() if s.master]
        if len(masters) != 1:
            raise ValueError(
                f"exactly one sensor must be the master (master: true), found {len(masters)}"
                + (f": {', '.join(masters)}" if masters else "")
            )
        for name, s in self.sensors.items():
            if s.same_placement_as is not None and s.same_placement_as not in self.sensors:
                raise ValueError(f"sensor '{name}': same_placement_as names no sensor ('{s.same_placement_as}')")
            if s.master and s.source is None:
                raise ValueError(f"sensor '{name}': the master needs a source")
        if self.initial_pose.from_sensor is not None:
            s = self.sensors.get(self.initial_pose.from_sensor)
            if s is None or s.type not in ("ABSOLUTE_POSITION", "ABSOLUTE_POSE"):
                raise ValueError(
                    f"initial_pose.from_sensor must name an ABSOLUTE_POSITION or ABSOLUTE_POSE sensor, "
                    f"got '{self.initial_pose.from_sensor}'"
                )
        if self.reference_features is not None:
            s = self.sensors.get(self.reference_features.sensor)
            if s is None or s.one_per is None:
                raise ValueError("reference_features.sensor must name a sensor with one_per")
        world = {p.suffix for spec in SENSOR_SPECS.values() for p in spec.parameters if p.world}
        for name, s in self.sensors.items():
            clash = world & set(s.parameters)
            if clash:
                raise ValueError(
                    f"sensor '{name}': '{sorted(clash)[0]}' is a world parameter, shared by every sensor: "
                    "set it under the top-level parameters"
                )
        return self

    def solver(self, mode: str) -> Solver:
        """The solver settings of ``mode`` (``'calibrate'`` or ``'track'``), defaults filled in."""
        if mode == "calibrate":
            return self.calibrate.over(_calibrate_defaults())
        if mode == "track":
            return self.track.over(_track_defaults())
        raise ValueError(f"mode must be 'calibrate' or 'track', got {mode!r}")

    @property
    def master(self) -> str:
        return next(n for n, s in self.sensors.items() if s.master)

    def csv_files(self) -> list[str]:
        return [s.source.file for s in self.sensors.values() if isinstance(s.source, CsvSource)]


def parse_config(data, source: str = "<configuration>", lines: dict | None = None) -> RoamfreeConfig:
    """Validate plain data (a YAML document's) into a :class:`RoamfreeConfig`."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: a configuration is a mapping (sensors:, initial_pose:, …), got {type(data).__name__}"
        )
    try:
        return RoamfreeConfig.model_validate(data)
    except ValidationError as e:
        raise from_validation_error(e, data, source, lines) from None


def read_config(path: str | Path) -> RoamfreeConfig:
    """Read and validate a configuration file (module comment)."""
    data, lines = read_yaml(path)
    return parse_config(data, str(path), lines)
