"""YAML configuration of a fusion problem: sensors, sources, calibration parameters, solver.

* :func:`read_config` reads and validates a file into a :class:`RoamfreeConfig`
  (:mod:`~roamfree.config.schema`, :mod:`~roamfree.config.sensors`,
  :mod:`~roamfree.config.parameters`); faults are one-line :class:`ConfigError`\\ s.
* :func:`load_config` builds the :class:`roamfree.FusionProblem` it describes and the
  readings of a log (:class:`~roamfree.config.session.Session`).
* :func:`node_spec_from_config` makes the live ROS 2 node's :class:`roamfree.ros2.NodeSpec`
  from the same file (:mod:`~roamfree.config.node`).
* :func:`~roamfree.config.calibrated.write_calibrated` writes a configuration back with the
  estimates in place and their 1σ (``sigma:`` fields).

docs/configuration.md documents every field.
"""

from .errors import ConfigError
from .node import node_spec_from_config
from .schema import RoamfreeConfig, parse_config, read_config
from .session import Session, load_config

__all__ = [
    "ConfigError",
    "RoamfreeConfig",
    "Session",
    "load_config",
    "node_spec_from_config",
    "parse_config",
    "read_config",
]
