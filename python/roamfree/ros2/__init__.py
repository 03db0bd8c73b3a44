"""roamfree as a live ROS 2 node: online pose tracking and sensor calibration from topics.

* :mod:`~roamfree.ros2.spec`: :class:`NodeSpec`, what the node needs from a configuration (a
  problem factory, the topics with their conversions, the node's options);
* :mod:`~roamfree.ros2.tracker`: :class:`LiveTracker`, the estimator without ROS (messages in,
  readings added, counts, estimates out);
* :mod:`~roamfree.ros2.messages`: estimates → ``TransformStamped``, ``Odometry``,
  ``DiagnosticArray``;
* :mod:`~roamfree.ros2.node`: the rclpy node and the ``roamfree-ros2`` command;
* :mod:`~roamfree.ros2.tf2_msgs_build`: builds ``tf2_msgs/TFMessage`` for pip-installed ROS 2.

Importing this package does not import rclpy (only :mod:`~roamfree.ros2.node` and
:mod:`~roamfree.ros2.messages`' functions do, when called); docs/ros2.md has the details.
"""

from .spec import NodeSpec, load_node_spec, write_parameters_yaml
from .tracker import Estimate, LiveTracker, TopicTally

__all__ = ["Estimate", "LiveTracker", "NodeSpec", "TopicTally", "load_node_spec", "write_parameters_yaml"]
