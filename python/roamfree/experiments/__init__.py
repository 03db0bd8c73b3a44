"""Reproductions of the ROAMFREE paper's experiments in simulation.

* :mod:`~roamfree.experiments.lurch_setup`: the LURCH wheelchair's fusion problem (the paper's
  listings 1-4) and its readings fed in time order;
* :mod:`~roamfree.experiments.lurch_calibration`: the 60 s offline calibration (Tables 1, 2);
* :mod:`~roamfree.experiments.lurch_online`: the 10 s fixed-lag online run (Fig. 11);
* :mod:`~roamfree.experiments.lurch_report`: tables and figures beside the paper's numbers
  (:mod:`~roamfree.experiments.paper`).

``roamfree demo`` runs them; ``docs/lurch.md`` discusses the results.
"""

from .lurch_calibration import CalibrationResult, calibrate
from .lurch_online import OnlineResult, track
from .lurch_setup import LurchParameters

__all__ = ["CalibrationResult", "LurchParameters", "OnlineResult", "calibrate", "track"]
