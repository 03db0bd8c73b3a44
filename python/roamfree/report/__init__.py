"""Reports of a run: an HTML page with PNG figures, from plain data.

* :mod:`~roamfree.report.record`: :class:`RunRecord` (trajectory, ground truth, absolute
  readings, :class:`ParameterHistory` per parameter, :class:`SensorResiduals` per sensor,
  metadata) and :func:`residual_statistics`.
* :mod:`~roamfree.report.alignment`: Umeyama alignment (SE(2), SE(3), Sim(3)) and the absolute
  trajectory error.
* :mod:`~roamfree.report.figures` and :mod:`~roamfree.report.page`: :func:`write_report`.
"""

from .alignment import Alignment, TrajectoryError, absolute_trajectory_error, align, associate, umeyama
from .page import write_report
from .record import ParameterHistory, ResidualStatistics, RunRecord, SensorResiduals, residual_statistics

__all__ = [
    "Alignment",
    "ParameterHistory",
    "ResidualStatistics",
    "RunRecord",
    "SensorResiduals",
    "TrajectoryError",
    "absolute_trajectory_error",
    "align",
    "associate",
    "residual_statistics",
    "umeyama",
    "write_report",
]
