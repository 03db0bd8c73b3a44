"""What the simulator returns: time-stamped :class:`Readings` of one sensor and the
:class:`GroundTruth` poses."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np


class GroundTruth(NamedTuple):
    """True poses at the ticks (t0 included). Unpacks as (t, poses)."""

    t: np.ndarray  # (N,)
    poses: np.ndarray  # (N, 7) [x, y, z, qw, qx, qy, qz]


# eq=False: element-wise array comparison has no single truth value.
@dataclasses.dataclass(frozen=True, eq=False)
class Readings:
    """Time-stamped measurements of one sensor.

    t    : (K,) reading times
    z    : (K, d) measurements
    cov  : measurement covariance to pass to the estimator: (d, d) for every reading, or
           (K, d, d), one per reading, when the noise depends on the reading (e.g. a camera's
           grows with the distance); :meth:`covariance` gives reading i's either way
    ids  : (K,) int feature ids, only for feature readings, else None
    name : sensor name (also selects the noise sub-stream)
    """

    t: np.ndarray
    z: np.ndarray
    cov: np.ndarray
    ids: np.ndarray | None = None
    name: str = ""

    def __len__(self) -> int:
        return len(self.t)

    def covariance(self, i: int) -> np.ndarray:
        """The (d, d) covariance of reading i."""
        return self.cov if self.cov.ndim == 2 else self.cov[i]

    def select(self, mask) -> Readings:
        """The readings where ``mask`` (boolean or index array) holds, same name."""
        cov = self.cov if self.cov.ndim == 2 else self.cov[mask]
        ids = None if self.ids is None else self.ids[mask]
        return Readings(self.t[mask], self.z[mask], cov, ids, self.name)
