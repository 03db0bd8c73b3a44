"""Which estimated parameters the data could not determine.

A calibration returns a number for every parameter it estimates, whether or not the readings
said anything about it: a diff-drive baseline L on a straight drive (ω = 0: L does not enter the
predicted wheel speeds), a lever arm along an axis the robot never turns about, a gain and a
bias that only their sum reaches. The check reads the **joint marginal covariance** Σ of all
estimated constant parameters at the estimate (one factorization,
:meth:`roamfree.FusionProblem.get_joint_parameter_covariance`) and compares it with what the
user needs to know each parameter to — its *tolerance* τ (the configuration's ``tolerance``,
else the defaults of :class:`~roamfree.config.schema.Observability`: ``length`` for
displacements and feature positions, ``angle_deg`` for orientations, else ``relative`` × the
smaller of the parameter's size — its initial, nominal or typical value — and its estimate, so
that a scale that collapsed towards 0 is judged against what it became):

* scale each tangent component by its tolerance, ``S = D⁻¹ Σ D⁻¹`` with ``D = diag(τ)``;
* every eigenvalue λ of S above 1 is a direction ``v`` of the parameter space whose 1σ,
  ``√λ``, is more than its tolerance: **not determined**. When ``v`` is (almost) one component
  that parameter is named; otherwise the combination is (``only the combination … is
  determined``), as for two parameters of which the data see one function;
* a free parameter no reading reaches (``unconstrained``), or one whose covariance exists only
  because a singular information matrix was damped (huge variance), is not determined either;
* pairs correlated beyond ``observability.correlation`` (0.99) are reported too: each may be
  within tolerance while the data really determine one combination of them.

Components without a tolerance (a bias whose initial, nominal and typical values are all 0, and
no ``tolerance`` given) take part only through the correlation test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..api import SENSOR_SPECS
from .parameters import FIRST_SIGHT, Parameter, as_array
from .schema import Observability
from .sensors import DELAY

#: a component of an eigenvector at least this large (the largest being 1) is part of the direction
CONTRIBUTION = 0.3
#: how many parts of a combination a message names
MAX_LISTED = 4
LENGTH_SUFFIXES = ("displacement", "Fposition")


@dataclass
class Estimated:
    """One estimated constant parameter: its name, tangent component labels, tolerance per
    component (``None`` where there is none), and the unit of its tangent (for messages)."""

    name: str
    labels: list[str]
    tolerance: list[float | None]
    unit: str = ""
    #: tangent σ is shown in degrees (quaternions)
    degrees: bool = False


@dataclass
class Finding:
    """A parameter, or a combination of parameters, the data did not determine."""

    parameters: list[str]
    message: str
    #: 1σ of the direction in units of its tolerance (inf: unconstrained)
    sigma_in_tolerances: float = math.inf
    kind: str = "undetermined"  #: 'undetermined', 'unconstrained' or 'correlated'


@dataclass
class ObservabilityReport:
    findings: list[Finding] = field(default_factory=list)
    #: the parameters checked
    checked: list[str] = field(default_factory=list)
    #: the information matrix was singular (its damped inverse was used)
    regularized: bool = False
    #: marginal 1σ per parameter (tangent components), from the joint covariance
    sigmas: dict = field(default_factory=dict)

    @property
    def undetermined(self) -> set[str]:
        return {p for f in self.findings if f.kind != "correlated" for p in f.parameters}


def _axes(n: int) -> list[str]:
    return ["x", "y", "z"] if n == 3 else [str(i) for i in range(n)]


def describe(
    name: str, suffix: str, domain: str, dim: int, config, obs: Observability, initial, spec_p, estimate=None
) -> Estimated:
    """The :class:`Estimated` entry of one parameter (its tolerances from ``config``, a
    :class:`Parameter` or a :class:`Misalignment`, and the defaults)."""
    if domain == "QUATERNION":
        tol = getattr(config, "tolerance_deg", None)
        tol = obs.angle_deg if tol is None else tol
        t = np.radians(np.broadcast_to(as_array(tol), (3,)))
        return Estimated(name, [f"{name}[{a}]" for a in "xyz"], list(t), "deg", degrees=True)
    n = dim if domain == "EUCLIDEAN" else 6
    labels = [name] if n == 1 else [f"{name}[{a}]" for a in _axes(n)]
    given = getattr(config, "tolerance", None)
    if given is not None:
        return Estimated(name, labels, list(np.broadcast_to(as_array(given), (n,))))
    if suffix in LENGTH_SUFFIXES:
        return Estimated(name, labels, [obs.length] * n, "m")
    scales = [np.zeros(n)]
    if initial is not None:
        scales.append(np.abs(as_array(initial))[:n])
    if spec_p is not None:
        if spec_p.nominal is not None:
            scales.append(np.abs(np.asarray(spec_p.nominal, dtype=float)))
        scales.append(np.abs(np.asarray(spec_p.typical, dtype=float)))
    scale = np.max(np.stack([np.broadcast_to(s, (n,)) for s in scales]), axis=0)
    if estimate is not None:
        # a scale-like parameter that collapsed towards 0 (a baseline on a straight drive) is known
        # relative to what it became, not to what it was
        scale = np.minimum(scale, np.abs(as_array(estimate))[:n])
    return Estimated(name, labels, [obs.relative * s if s > 0 else None for s in scale])


def estimated_parameters(session) -> tuple[list[Estimated], list[str]]:
    """The estimated constant parameters of a :class:`~roamfree.config.session.Session`, and
    the names of the time-varying ones (which have no covariance to check)."""
    problem = session.problem
    cfg = session.config
    obs = cfg.observability
    out: list[Estimated] = []
    varying: list[str] = []
    aliases = {s.name for s in cfg.shared_parameters}
    seen: set[str] = set()

    def add(name, suffix, domain, dim, config, initial, spec_p):
        if name in seen or name in aliases or problem.is_parameter_fixed(name):
            return
        seen.add(name)
        if problem.is_time_varying(name):
            varying.append(name)
            return
        estimate = problem.get_parameter(name) if domain == "EUCLIDEAN" else None
        out.append(describe(name, suffix, domain, dim, config, obs, initial, spec_p, estimate))

    for logical in session.sources.sensors:
        s = logical.config
        holder = logical.family or logical.name
        if s.same_placement_as is None:
            if s.displacement is not None and not s.displacement.fixed:
                add(
                    f"{holder}_displacement", "displacement", "EUCLIDEAN", 3, s.displacement, s.displacement.value, None
                )
            if s.misalignment is not None and not s.misalignment.fixed:
                add(f"{holder}_misalignment", "misalignment", "QUATERNION", 4, s.misalignment, None, None)
        by_suffix = {p.suffix: p for p in SENSOR_SPECS[s.type].parameters}
        for suffix, p in s.parameters.items():
            if p.fixed:
                continue
            spec_p = by_suffix.get(suffix)
            name = suffix if spec_p is not None and spec_p.world else f"{logical.name}_{suffix}"
            if name not in problem.parameters:
                continue  # a feature never seen: not added
            domain, dim = ("EUCLIDEAN", 1) if suffix == DELAY else (spec_p.domain, spec_p.dim)
            initial = None if p.value == FIRST_SIGHT else p.initial(logical.key)
            add(name, suffix, domain, dim, p, initial, spec_p)
    for name, p in cfg.parameters.items():
        if not p.fixed and name in problem.parameters:
            add(name, name, "EUCLIDEAN", len(as_array(p.value)), p, p.value, None)
    return out, varying


def check(problem, estimated: list[Estimated], obs: Observability) -> ObservabilityReport:
    """The findings (module comment) for the parameters ``estimated`` of ``problem``."""
    report = ObservabilityReport(checked=[e.name for e in estimated])
    if not estimated:
        return report
    joint = problem.get_joint_parameter_covariance([e.name for e in estimated])
    report.regularized = joint.regularized
    cov = joint.covariance
    labels = [lab for e in estimated for lab in e.labels]
    tol = np.array([np.nan if t is None else t for e in estimated for t in e.tolerance])
    owner = [e for e in estimated for _ in e.labels]
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    for e in estimated:
        sl = joint.blocks[e.name]
        report.sigmas[e.name] = np.degrees(sigma[sl]) if e.degrees else sigma[sl]
    unconstrained = set(joint.unconstrained)
    for name in joint.unconstrained:
        report.findings.append(
            Finding([name], f"{name}: no reading depends on it; it kept its initial value", kind="unconstrained")
        )
    keep = [i for i in range(len(labels)) if np.isfinite(tol[i]) and owner[i].name not in unconstrained]
    if keep:
        D = np.diag(1.0 / tol[keep])
        S = D @ cov[np.ix_(keep, keep)] @ D
        values, vectors = np.linalg.eigh(0.5 * (S + S.T))
        for lam, v in sorted(zip(values, vectors.T), key=lambda p: -p[0]):
            if not lam > 1.0:
                break
            report.findings.append(
                _direction(lam, v, [keep[i] for i in range(len(keep))], labels, tol, sigma, owner, joint)
            )
    _correlations(report, cov, labels, sigma, owner, obs, unconstrained)
    return report


def _fmt(owner: Estimated, value: float) -> str:
    if owner.degrees:
        return f"{math.degrees(value):.3g}°"
    return f"{value:.3g}{(' ' + owner.unit) if owner.unit else ''}"


def _direction(lam, v, index, labels, tol, sigma, owner, joint) -> Finding:
    v = v / v[np.argmax(np.abs(v))]
    parts = sorted(((index[i], v[i]) for i in range(len(v)) if abs(v[i]) >= CONTRIBUTION), key=lambda p: -abs(p[1]))
    k = math.sqrt(lam)
    singular = (
        " (the information matrix is singular: no reading determines it)" if joint.regularized and k > 1e3 else ""
    )
    names = sorted({owner[i].name for i, _ in parts})
    if len(parts) == 1:
        i = parts[0][0]
        msg = (
            f"{labels[i]} is not determined by the data: 1σ = {_fmt(owner[i], sigma[i])}, "
            f"{k:.3g}× its tolerance {_fmt(owner[i], tol[i])}{singular}"
        )
    else:
        shown = parts[:MAX_LISTED]
        more = f" and {len(parts) - len(shown)} more" if len(parts) > len(shown) else ""
        each = ", ".join(f"{labels[i]} (1σ {_fmt(owner[i], sigma[i])}, weight {c:+.2f})" for i, c in shown)
        msg = f"only a combination of {each}{more} is determined: along it, 1σ is {k:.3g}× the tolerances{singular}"
    return Finding(names, msg, k)


def _correlations(report, cov, labels, sigma, owner, obs, unconstrained) -> None:
    flagged = report.undetermined
    n = len(labels)
    for i in range(n):
        for j in range(i + 1, n):
            if owner[i].name == owner[j].name or owner[i].name in unconstrained or owner[j].name in unconstrained:
                continue
            if sigma[i] == 0 or sigma[j] == 0:
                continue
            rho = cov[i, j] / (sigma[i] * sigma[j])
            if abs(rho) > obs.correlation and not {owner[i].name, owner[j].name} <= flagged:
                report.findings.append(
                    Finding(
                        [owner[i].name, owner[j].name],
                        f"{labels[i]} and {labels[j]} are determined mostly together (correlation {rho:+.3f}): "
                        "the data see a combination of them; fix one, or add a prior, if you need both",
                        kind="correlated",
                    )
                )


def parameter_config_of(session, name: str) -> Parameter | None:
    """The :class:`Parameter` configuration behind a parameter name (None if not found)."""
    cfg = session.config
    if name in cfg.parameters:
        return cfg.parameters[name]
    for logical in session.sources.sensors:
        for suffix, p in logical.config.parameters.items():
            if name in (f"{logical.name}_{suffix}", suffix):
                return p
    return None
