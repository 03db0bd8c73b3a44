"""Data in and out of roamfree: readings from logs, trajectories to files.

* :mod:`~roamfree.io.readings`: :class:`Reading` (one time-stamped reading of one sensor, as
  :meth:`roamfree.FusionProblem.add_measurement` takes it), :class:`ReadingSeries` (one sensor's
  readings as columns) and :func:`merge_readings` (several sources → one time-ordered stream).
* :mod:`~roamfree.io.csv_reader`: :class:`CsvSpec` (a column mapping) and :func:`read_csv`.
* :mod:`~roamfree.io.bag_reader`: :class:`BagReader` for ROS 1 / ROS 2 bags, with one
  :class:`TopicSpec` per topic (:mod:`~roamfree.io.ros_topics`: time stamps, covariance policy,
  counts) and the standard messages' conversions (:mod:`~roamfree.io.ros_messages`).
* :mod:`~roamfree.io.geodesy`: latitude, longitude, altitude → local ENU (:class:`LocalEnu`).
* :mod:`~roamfree.io.trajectory`: TUM and KITTI trajectory files.

Every reader's bad input raises :class:`ReadError` with a one-line message. Conventions are
roamfree's (SI units, quaternions (w, x, y, z), poses ``[x y z qw qx qy qz]``); docs/io.md
lists the formats, frames and what each ROS message becomes.
"""

from .bag_reader import BagReader, bag_topics
from .csv_reader import CsvSpec, read_csv
from .errors import ReadError
from .geodesy import GeodeticPoint, LocalEnu, enu_to_geodetic, geodetic_to_enu
from .readings import Reading, ReadingSeries, merge_readings, ordered, reorder_within
from .ros_topics import MessageConverter, TopicCounts, TopicSpec
from .trajectory import read_kitti, read_tum, write_kitti, write_tum

__all__ = [
    "BagReader",
    "CsvSpec",
    "GeodeticPoint",
    "LocalEnu",
    "MessageConverter",
    "ReadError",
    "Reading",
    "ReadingSeries",
    "TopicCounts",
    "TopicSpec",
    "bag_topics",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "merge_readings",
    "ordered",
    "read_csv",
    "read_kitti",
    "read_tum",
    "reorder_within",
    "write_kitti",
    "write_tum",
]
