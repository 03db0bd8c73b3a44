"""Time-stamped readings and their replay order.

A :class:`Reading` is what :meth:`roamfree.FusionProblem.add_measurement` takes, plus where
it came from: ``problem.add_measurement(*reading[:4])``. Its ``z`` is in the units and frame
the sensor type documents (docs/sensors.md) and ``cov`` is its covariance, an m×m matrix
(m = len(z), or one less per quaternion in z, whose 3 rotation axes it covers).

Readers produce readings lazily: a bag reader yields one reading at a time, a CSV file is held
as columns (:class:`ReadingSeries`, a few arrays rather than millions of objects) and yields
its rows as readings when iterated. :func:`merge_readings` interleaves time-ordered sources into
one time-ordered stream for replay, with a fixed tie rule (equal stamps keep the order in which
the sources are listed, then each source's own order: list the master sensor first, so that a
reading at a master tick finds its pose there). :func:`reorder_within` turns a stream that is
only nearly ordered (a bag in receive order, read by header stamps) into an ordered one with a
bounded buffer; a reading later than its window is an error, never dropped.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .errors import ReadError


class Reading(NamedTuple):
    """One reading of one sensor.

    ``sensor``: the name of the sensor in the problem; ``t``: time stamp (s); ``z``: (n,)
    reading; ``cov``: (m, m) covariance of ``z``; ``source``: where it came from (bag topic or
    CSV file), for messages.
    """

    sensor: str
    t: float
    z: np.ndarray
    cov: np.ndarray
    source: str = ""


# eq=False: element-wise array comparison has no single truth value.
@dataclass(frozen=True, eq=False)
class ReadingSeries:
    """The readings of one sensor from one source, held as columns.

    ``t``: (N,) time stamps (s), non-decreasing; ``z``: (N, n); ``cov``: (m, m) shared by every
    reading, or (N, m, m) one per reading; ``skipped``: rows left out and why (reason → count).
    Iterating yields :class:`Reading` objects one by one.
    """

    sensor: str
    t: np.ndarray
    z: np.ndarray
    cov: np.ndarray
    source: str = ""
    skipped: dict = field(default_factory=dict)

    def __post_init__(self):
        n = self.t.shape[0]
        if self.t.ndim != 1 or self.z.ndim != 2 or self.z.shape[0] != n:
            raise ValueError(f"{self.source}: t must be (N,) and z (N, n), got {self.t.shape} and {self.z.shape}")
        if not (self.cov.ndim == 2 or (self.cov.ndim == 3 and self.cov.shape[0] == n)):
            raise ValueError(f"{self.source}: cov must be (m, m) or (N, m, m), got {self.cov.shape}")

    @classmethod
    def from_arrays(cls, sensor: str, t, z, cov, source: str = "") -> ReadingSeries:
        """From array-likes, e.g. ``ReadingSeries.from_arrays('GPS', gps.t, gps.z, gps.cov)`` for a
        :class:`roamfree.sim.Readings`; ``z`` of shape (N,) is taken as N one-value readings."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        z = np.asarray(z, dtype=np.float64)
        return cls(str(sensor), t, z.reshape(-1, 1) if z.ndim == 1 else z, np.asarray(cov, dtype=np.float64), source)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, i: int) -> Reading:
        cov = self.cov if self.cov.ndim == 2 else self.cov[i]
        return Reading(self.sensor, float(self.t[i]), self.z[i], cov, self.source)

    def __iter__(self) -> Iterator[Reading]:
        for i in range(len(self)):
            yield self[i]


def ordered(readings: Iterable[Reading], what: str = "") -> Iterator[Reading]:
    """Pass ``readings`` through, raising :class:`ReadError` where a time stamp goes back
    (``what`` names the stream in the message; by default the reading's source)."""
    last = -np.inf
    for r in readings:
        if r.t < last:
            raise ReadError(
                f"{r.source or what or 'readings'}: readings are not in time order (sensor '{r.sensor}' at t={r.t!r} after "
                f"t={last!r}); sort the source, or read it through reorder_within"
            )
        last = r.t
        yield r


def merge_readings(*sources: Iterable[Reading]) -> Iterator[Reading]:
    """One time-ordered stream from several time-ordered sources, lazily.

    Readings with equal time stamps come in the order of ``sources``, then in each source's own
    order. A source whose stamps go back raises :class:`ReadError` naming it when that reading
    is reached.
    """
    # heapq.merge breaks ties by the index of the iterable, and takes one item at a time from
    # each, so equal stamps keep the order of the sources and within each source.
    checked = [ordered(source, f"source {k}") for k, source in enumerate(sources)]
    return heapq.merge(*checked, key=lambda r: r.t)


def reorder_within(
    readings: Iterable[Reading],
    window: float,
    what: str = "",
    rank: Callable[[Reading], int] | None = None,
) -> Iterator[Reading]:
    """Sort a stream whose stamps are out of order by at most ``window`` seconds.

    A reading is held until one stamped at least ``window`` later has been seen, so at most
    ``window`` seconds of readings are buffered. Equal stamps come by ``rank`` (e.g. the order
    in which a configuration lists the topics), then in input order. A reading
    older than one already delivered raises :class:`ReadError` (it arrived more than ``window``
    late): nothing is dropped silently.
    """
    if not window >= 0.0:
        raise ValueError(f"reorder window must be a non-negative number of seconds, got {window!r}")
    heap: list[tuple[float, int, int, Reading]] = []
    counter = itertools.count()
    newest = -np.inf
    delivered = -np.inf
    for r in readings:
        if r.t < delivered:
            raise ReadError(
                f"{r.source or what or 'readings'}: sensor '{r.sensor}' reading stamped t={r.t!r} arrived after readings up to "
                f"t={delivered!r} were delivered (more than {window:g} s late); increase the reorder window"
            )
        heapq.heappush(heap, (r.t, 0 if rank is None else rank(r), next(counter), r))
        newest = max(newest, r.t)
        while heap and heap[0][0] <= newest - window:
            delivered = heap[0][0]
            yield heapq.heappop(heap)[3]
    while heap:
        yield heapq.heappop(heap)[3]
