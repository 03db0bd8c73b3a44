"""``roamfree calibrate --split-check``: calibrate the log's two halves apart and compare.

The 1σ of a calibration comes from the information matrix at the minimum: it is the right
uncertainty only if the model explains the data (white noise of the configured covariance, no
unmodelled motion, constant parameters). The eigenvalue check
(:mod:`roamfree.config.observability`) cannot see a model that is wrong in this way: the
parameter is determined, just not to the precision claimed. Two halves of one log, calibrated
independently, can. For a consistent estimator the two estimates a, b of a parameter are
independent with covariances Σa, Σb (disjoint readings; but see below on the second half's
first pose), so per component

    z_k = (b − a)_k / √(σa_k² + σb_k²)  ~  N(0, 1),

with, for a rotation, (b − a) the tangent vector δθ of ``b = a ⊗ exp(δθ)`` (the axes and
convention of the calibrated file's ``sigma_deg``). A |z_k| above :data:`Z_LIMIT` happens by
chance with probability 0.27 % per component; the check then says that the parameter's σ
understates its real uncertainty, by at least the factor |z|/√2 for equal halves.

The halves: the readings of the whole run split at the master reading nearest the middle.
The first half starts as the whole run does. The second is placed by the same rule when the
configuration places the first pose from a sensor's reading (``initial_pose.from_sensor``);
otherwise it starts at that master reading's pose taken from the whole-log solution, held
fixed or with the configured prior as the configured initial pose is. That couples the halves:
where the model is wrong the whole-log pose is too, and it pulls the second half's estimate
toward the first, so the check then understates the disagreement, never invents one. Features (the
positions a ``FIXED_FEATURE_*`` sensor estimates) are left out: each half sees other ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.observability import check, estimated_parameters
from ..config.schema import InitialPose
from ..config.session import Session
from ..quaternions import quat_conj, quat_mul
from .progress import Progress
from .run import CHUNK, replay, solve_batch

#: |z| above which two halves are said to disagree (3σ: 0.27 % by chance per component)
Z_LIMIT = 3.0


@dataclass
class SplitFinding:
    """One parameter's two half-log estimates and their normalized difference."""

    name: str
    first: list
    second: list
    sigma_first: list
    sigma_second: list
    #: the difference per component (for a rotation, δθ in degrees about the sensor axes)
    difference: list
    z: list
    unit: str

    @property
    def consistent(self) -> bool:
        return bool(np.all(np.abs(self.z) <= Z_LIMIT))

    @property
    def message(self) -> str:
        k = int(np.argmax(np.abs(self.z)))
        if self.unit == "deg":
            unit, what = "°", f"about the sensor's {'xyz'[k]} axis"
        else:
            unit, what = "", f"in component [{k}]" if len(self.z) > 1 else "in value"
        return (
            f"{self.name}: the log's two halves give estimates {abs(self.difference[k]):.3g}{unit} apart {what} "
            f"({abs(self.z[k]):.1f} σ of their combined 1σ): its 1σ understates the uncertainty, the model does "
            "not explain this log to that precision"
        )

    def as_dict(self) -> dict:
        return {**self.__dict__, "consistent": self.consistent}


def _rotation_difference_deg(qa, qb) -> np.ndarray:
    """δθ (°) with qb = qa ⊗ exp(δθ)."""
    d = quat_mul(quat_conj(qa), np.asarray(qb, dtype=float))
    d = d if d[0] >= 0 else -d
    s = np.linalg.norm(d[1:])
    return np.degrees(2 * np.arctan2(s, d[0]) * d[1:] / s) if s > 0 else np.zeros(3)


def _second_half_config(config, t_split: float, pose_at_split):
    """The configuration of the second half: its first pose at ``t_split``, from the whole run."""
    ip = config.initial_pose
    second = config.model_copy(deep=True)
    if ip.from_sensor is not None:
        # placed by the same rule as the first half: independent of the whole run
        second.initial_pose = ip.model_copy(update={"t0": None})
        return second
    # a free first pose needs a prior; without a configured one, the gauge is held fixed
    fixed = ip.is_fixed or ip.std is None
    second.initial_pose = InitialPose(pose=[float(v) for v in pose_at_split], t0=t_split, fixed=fixed,
                                      std=None if fixed else ip.std)  # fmt: skip
    return second


def _calibrate(config, log, config_path, start: float, duration: float):
    session = Session(config, log, "calibrate", config_path=config_path, duration=duration, start=start)
    progress = Progress(False)
    state = replay(session, progress, session.solver.rate, CHUNK)
    solve_batch(session, state, progress, session.solver.iterations)
    estimated, _ = estimated_parameters(session)
    report = check(session.problem, estimated, config.observability)
    return session, estimated, report


def split_check(session, t: np.ndarray, X: np.ndarray, log_first: float) -> list[SplitFinding]:
    """Calibrate the two halves of ``session``'s run apart (module comment); ``t``, ``X``: the
    whole-log trajectory; ``log_first``: the time of the log's first reading."""
    if len(t) < 4:
        raise ValueError("the run is too short to split in two")
    middle = 0.5 * (t[0] + t[-1])
    k = int(np.clip(np.searchsorted(t, middle), 1, len(t) - 2))
    t_split = float(t[k])
    # the second half's readings start after the pose at t_split: half way to the next pose
    start_second = 0.5 * (t[k] + t[k + 1]) - log_first
    config, path = session.config, session.config_path
    session_a, estimated_a, report_a = _calibrate(
        config, session.log, path, session.start, t_split - log_first - session.start
    )
    session_b, estimated_b, report_b = _calibrate(_second_half_config(config, t_split, X[k]), session.log, path,
                                                  start_second, float(t[-1]) - log_first - start_second + 1e-3)  # fmt: skip
    in_second = {e.name for e in estimated_b} - session.feature_parameters
    findings = []
    for e in estimated_a:
        sa, sb = report_a.sigmas.get(e.name), report_b.sigmas.get(e.name)
        if e.name not in in_second or sa is None or sb is None:
            continue
        a = np.atleast_1d(session_a.problem.get_parameter(e.name))
        b = np.atleast_1d(session_b.problem.get_parameter(e.name))
        diff = _rotation_difference_deg(a, b) if e.degrees else b - a
        sa, sb = np.atleast_1d(sa), np.atleast_1d(sb)
        z = diff / np.sqrt(sa**2 + sb**2)
        findings.append(SplitFinding(e.name, a.tolist(), b.tolist(), sa.tolist(), sb.tolist(), diff.tolist(),
                                     z.tolist(), "deg" if e.degrees else ""))  # fmt: skip
    return findings
