"""Pose graphs from g2o files: load, optimize, read the poses, save.

.. code-block:: python

    import roamfree as rf

    problem = rf.g2o.load("sphere2500.g2o")
    stats = problem.optimize(solver=rf.SolverMethod.LEVENBERG_MARQUARDT, max_iterations=100)
    ids, poses = problem.poses()        # (N,), (N, 3) [x y θ] or (N, 7) [x y z qw qx qy qz]
    problem.save("sphere2500_optimized.g2o")

Conventions:

* An edge (i, j) measures the pose of j in the frame of i. The cost is
  ``½ Σ eᵀ Ω e`` with ``e = Log(Z⁻¹ X_i⁻¹ X_j)``, which is GTSAM's ``graph.error()`` of the same
  file read by ``gtsam.readG2o`` (not g2o's χ²: no factor ½ there, and its 3-D rotation error
  is the quaternion's vector part).
* Quaternions are **(w, x, y, z)** in roamfree (``poses()``); the g2o file stores them
  x y z w. They are normalized on reading. 2-D headings are wrapped to (−π, π].
* The first vertex of the file (or those on ``FIX`` lines) is held fixed at its initial value.
* Tags other than ``VERTEX_SE2``, ``EDGE_SE2``, ``VERTEX_SE3:QUAT``, ``EDGE_SE3:QUAT`` and ``FIX``
  are skipped and counted in :attr:`PoseGraph.skipped`.
* An information matrix that is not positive definite is refused (``ValueError`` naming the
  line and the edge) unless ``indefinite_information`` is ``"NEAREST_PSD"`` (negative
  eigenvalues set to 0) or ``"BLOCK_DIAGONAL"`` (translation–rotation coupling dropped).
"""

from __future__ import annotations

import enum
import os

import numpy as np

from . import _core
from .api import SolverMethod, SolveStats


class IndefiniteInformation(str, enum.Enum):
    """What to do with an edge whose information matrix is not positive definite."""

    #: refuse the file, naming the first such edge
    REJECT = "REJECT"
    #: nearest positive semi-definite matrix (Frobenius norm): negative eigenvalues set to 0
    NEAREST_PSD = "NEAREST_PSD"
    #: keep the translation and rotation diagonal blocks only (the information SE-Sync uses)
    BLOCK_DIAGONAL = "BLOCK_DIAGONAL"


class PoseGraph:
    """A pose-graph problem read from a g2o file (use :func:`load`)."""

    def __init__(self, core: _core.PoseGraph, path: str):
        self._core = core
        self.path = path
        info = core.info()
        #: 2 or 3
        self.dimension: int = info["dimension"]
        self.vertex_count: int = info["vertices"]
        self.edge_count: int = info["edges"]
        #: ids of the vertices held fixed (the gauge)
        self.fixed_ids: list[int] = list(info["fixed_ids"])
        #: edges whose information matrix was not positive definite and was repaired
        self.repaired_edges: int = info["repaired_edges"]
        #: lines with tags this reader does not handle, counted per tag
        self.skipped: dict[str, int] = dict(info["skipped"])

    def optimize(
        self,
        solver: SolverMethod = SolverMethod.LEVENBERG_MARQUARDT,
        max_iterations: int = 100,
        function_tolerance: float | None = None,
        step_tolerance: float | None = None,
    ) -> SolveStats:
        """Minimise the cost from the current poses (the GIL is released meanwhile).

        ``function_tolerance`` / ``step_tolerance``: the solver's stop rules (relative cost
        decrease, largest step component); ``None`` keeps the solver's defaults. Raises
        :class:`roamfree.SolverError` if the solver fails (the poses are then left as they were).
        """
        if isinstance(max_iterations, bool) or int(max_iterations) != max_iterations or max_iterations < 0:
            raise ValueError(f"max_iterations must be a non-negative integer, got {max_iterations!r}")
        s = self._core.optimize(
            SolverMethod(solver).value,
            int(max_iterations),
            None if function_tolerance is None else float(function_tolerance),
            None if step_tolerance is None else float(step_tolerance),
        )
        return SolveStats(**s)

    def cost(self) -> float:
        """``½ Σ eᵀ Ω e`` at the current poses (GTSAM's ``graph.error()``)."""
        return self._core.cost()

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertex ids (N,) and poses in file order: (N, 3) ``[x y θ]`` or (N, 7) ``[x y z qw qx qy qz]``."""
        return self._core.poses()

    def save(self, path: str | os.PathLike) -> None:
        """Write the current poses and the edges (as read) as a g2o file."""
        self._core.save(os.fspath(path))

    def reset(self) -> None:
        """Put every pose back to its value in the file."""
        self._core.reset()

    def trace(
        self,
        solver: SolverMethod = SolverMethod.LEVENBERG_MARQUARDT,
        max_iterations: int = 100,
        function_tolerance: float | None = None,
        step_tolerance: float | None = None,
    ) -> list[dict]:
        """Cost and step after each iteration, replayed from the current poses with budgets
        1, 2, … (O(n²) iterations: a diagnostic for one file). The poses are left unchanged."""
        rows = self._core.trace(
            SolverMethod(solver).value,
            int(max_iterations),
            None if function_tolerance is None else float(function_tolerance),
            None if step_tolerance is None else float(step_tolerance),
        )
        keys = ("iteration", "cost", "step_max", "step_norm", "rejected_steps", "termination")
        return [dict(zip(keys, row)) for row in rows]

    def time_parts(self, repeats: int = 5) -> dict[str, float]:
        """Median seconds of one linearization of every edge, one cost evaluation and one warm
        Gauss-Newton iteration at the current poses."""
        return self._core.time_parts(int(repeats))

    def __repr__(self) -> str:
        return (
            f"PoseGraph('{self.path}', {self.dimension}-D, {self.vertex_count} poses, {self.edge_count} edges, "
            f"fixed {self.fixed_ids})"
        )


def load(
    path: str | os.PathLike,
    indefinite_information: IndefiniteInformation | str = IndefiniteInformation.REJECT,
) -> PoseGraph:
    """Read a g2o pose graph (``VERTEX_SE2``/``EDGE_SE2`` or ``VERTEX_SE3:QUAT``/``EDGE_SE3:QUAT``).

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` naming the line for a
    malformed one (or the edge for an information matrix that is not positive definite).
    """
    path = os.fspath(path)
    try:
        option = IndefiniteInformation(indefinite_information)
    except ValueError:
        names = ", ".join(o.value for o in IndefiniteInformation)
        raise ValueError(f"indefinite_information: unknown option {indefinite_information!r} ({names})") from None
    return PoseGraph(_core.PoseGraph.load(path, option.value), path)
