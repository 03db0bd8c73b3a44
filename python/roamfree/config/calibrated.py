"""The configuration written back after a calibration: the same file, with every estimated
parameter's ``value`` replaced by its estimate and a ``sigma`` field beside it.

``sigma`` is the marginal 1σ (square root of the diagonal of the parameter's covariance block
at the estimate) per tangent axis, in the value's units; for a misalignment it is
``sigma_deg``, degrees about the sensor's axes (the rotation vector δθ of ``q ⊗ exp(δθ)``), and
the misalignment is written as ``rpy_deg`` (or ``quaternion``, whichever the input used). A
feature initialized at first sight gets its estimated position, per key for a ``one_per``
sensor. A time-varying parameter gets its value at the end of the log and no sigma. The schema
accepts the ``sigma`` fields and ignores them, so the written file configures the next run
(e.g. ``roamfree track`` with the calibrated values).

Parameters the observability check found undetermined keep their estimate, with the finding
written as a comment in the header; nothing is silently presented as known.
"""

from __future__ import annotations

import copy
import datetime
from pathlib import Path

import numpy as np

from ..api import SENSOR_SPECS
from .parameters import quaternion_to_rpy_degrees
from .sensors import DELAY
from .yaml_io import dump_yaml


def _number(v) -> float | list[float]:
    a = np.atleast_1d(np.asarray(v, dtype=float))
    values = [float(f"{x:.10g}") for x in a]
    return values[0] if len(values) == 1 else values


def _sigma(v) -> float | list[float] | None:
    if v is None:
        return None
    a = np.atleast_1d(np.asarray(v, dtype=float))
    values = [float(f"{x:.3g}") for x in a]
    return values[0] if len(values) == 1 else values


def _mapping(node) -> dict:
    """A parameter's YAML node as a mapping (bare values were fixed: they stay as they are)."""
    return node if isinstance(node, dict) else None


def _key(key, node_values: dict | None):
    """The key a per-feature value is written under: the input's own spelling if it had one."""
    if node_values:
        for k in node_values:
            if str(k) == str(key):
                return k
    return key


def calibrated_data(session, raw: dict, sigmas: dict) -> dict:
    """A copy of the raw configuration ``raw`` (as read from YAML) with the estimates in place;
    ``sigmas``: parameter name → 1σ (tangent; degrees for quaternions) for those that have one."""
    problem = session.problem
    out = copy.deepcopy(raw)
    t_end = float(problem.get_newest_pose()[0])

    def value_of(name):
        if problem.is_time_varying(name):
            return problem.get_parameter(name, t=t_end)
        return problem.get_parameter(name)

    for logical in session.sources.sensors:
        s = logical.config
        holder = logical.family or logical.name
        node = out["sensors"][holder]
        if logical.family is None or logical.key == _first_key(session, holder):
            for part in ("displacement", "misalignment"):
                cfg = getattr(s, part)
                if cfg is None or cfg.fixed or s.same_placement_as is not None:
                    continue
                name = f"{holder}_{part}"
                entry = _mapping(node.get(part))
                if entry is None:
                    continue
                if part == "displacement":
                    entry["value"] = _number(value_of(name))
                    entry["sigma"] = _sigma(sigmas.get(name))
                else:
                    q = value_of(name)
                    if "quaternion" in entry:
                        entry["quaternion"] = _number(q)
                    else:
                        entry["rpy_deg"] = _number(quaternion_to_rpy_degrees(q))
                    entry["sigma_deg"] = _sigma(sigmas.get(name))
        specs = {p.suffix: p for p in SENSOR_SPECS[s.type].parameters}
        for suffix, p in s.parameters.items():
            if p.fixed:
                continue
            spec_p = specs.get(suffix)
            name = suffix if spec_p is not None and spec_p.world else f"{logical.name}_{suffix}"
            if suffix != DELAY and spec_p is None:
                continue
            entry = _mapping(node["parameters"][suffix])
            if entry is None or name not in problem.parameters:
                continue
            value = _number(value_of(name))
            sigma = None if problem.is_time_varying(name) else _sigma(sigmas.get(name))
            if logical.family is not None:
                values = entry["value"] if isinstance(entry["value"], dict) else {}
                entry["value"] = values
                values[_key(logical.key, values)] = value
                sig = entry.get("sigma") if isinstance(entry.get("sigma"), dict) else {}
                entry["sigma"] = sig
                sig[_key(logical.key, values)] = sigma
            else:
                entry["value"] = value
                entry["sigma"] = sigma
    for name, p in session.config.parameters.items():
        entry = _mapping(out.get("parameters", {}).get(name))
        if p.fixed or entry is None or name not in problem.parameters:
            continue
        entry["value"] = _number(value_of(name))
        entry["sigma"] = None if problem.is_time_varying(name) else _sigma(sigmas.get(name))
    return out


def _first_key(session, family: str):
    return next(s.key for s in session.sources.sensors if s.family == family)


def write_calibrated(path: str | Path, session, raw: dict, sigmas: dict, findings=(), log: str = "") -> Path:
    """Write the calibrated configuration (module comment) to ``path``."""
    data = calibrated_data(session, raw, sigmas)
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    header = [
        f"Calibrated by 'roamfree calibrate' on {when}" + (f" from {log}" if log else "") + ".",
        "Estimated parameters: value = the estimate, sigma = its marginal 1σ per tangent axis (the value's",
        "units; misalignments: sigma_deg, degrees about the sensor's axes). Time-varying: value at the end.",
    ]
    if findings:
        header.append("")
        header.append("NOT DETERMINED by the data (their values are not to be trusted):")
        header += [f"  - {f.message}" for f in findings]
    path = Path(path)
    path.write_text(dump_yaml(data, "\n".join(header)), encoding="utf-8")
    return path
