"""The readings a configuration maps from a log: bag topics and CSV columns → one time-ordered
stream of :class:`roamfree.io.Reading`, with the logical sensors they are for.

The log is a ROS bag (``.bag``, ``.db3``, ``.mcap``, or a ROS 2 bag directory) or a folder;
CSV ``file``\\ s are relative to the folder (the bag's folder for a bag). Everything is checked
before the first reading is delivered: a missing file, column or topic, or a topic of another
message type than configured, is a :class:`~roamfree.config.errors.ConfigError` line.

CSV extras beyond :func:`roamfree.io.read_csv`: ``where`` keeps the rows whose columns have the
given values and ``one_per`` splits the rows by a column's value into one logical sensor each
(the columns are read by ``read_csv`` too, with the same time column, so that rows line up);
``transform`` maps the columns to the reading, ``z = A c`` with covariance ``A Σ Aᵀ``; and
``variance_scale`` scales the covariance, ``D Σ D`` with ``D = diag(√s)``, for bag readings as
well. Equal time stamps come master first (:func:`roamfree.io.merge_readings`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import (
    BagReader,
    CsvSpec,
    LocalEnu,
    ReadError,
    Reading,
    ReadingSeries,
    TopicSpec,
    merge_readings,
    read_csv,
    reorder_within,
)
from ..io.ros_messages import normalize_msgtype
from .errors import ConfigError
from .schema import GroundTruth, ReferenceFeatures, RoamfreeConfig
from .sensors import BagSource, CsvSource, Sensor

BAG_SUFFIXES = (".bag", ".db3", ".mcap")


@dataclass
class LogicalSensor:
    """A sensor of the problem: its configuration, and for a ``one_per`` member the family
    (the configured sensor, which holds the placement) and its key."""

    name: str
    config: Sensor
    family: str | None = None
    key: object = None


@dataclass
class LogSources:
    """The logical sensors and their reading streams (module comment)."""

    sensors: list[LogicalSensor]
    streams: list[Iterable[Reading]]
    bag: BagReader | None
    enu: LocalEnu
    folder: Path
    #: per configured CSV sensor, rows left out (reason → count)
    skipped: dict = field(default_factory=dict)

    def readings(self) -> Iterator[Reading]:
        return merge_readings(*self.streams)


def is_bag(path: Path) -> bool:
    return path.suffix in BAG_SUFFIXES or (path.is_dir() and (path / "metadata.yaml").is_file())


def _key_name(value: float):
    return int(value) if float(value).is_integer() else value


def _csv_spec(name: str, src: CsvSource, s: Sensor, folder: Path, z=None, cov=None) -> CsvSpec:
    """The reader's spec of a CSV source; with ``z`` (other columns) and ``cov``, of those columns."""
    if cov is not None:
        covariance = dict(cov=cov)
    else:
        c = s.covariance
        covariance = dict(
            cov=None if c.value is None else np.asarray(c.value, dtype=float),
            variance_columns=c.variance_columns,
            std_columns=c.std_columns,
            covariance_columns=c.covariance_columns,
            cov_units=c.cov_units,
        )
    return CsvSpec(
        folder / src.file,
        name,
        time=src.time,
        z=list(z if z is not None else src.z),
        units=None if z is not None else src.units,
        time_scale=src.time_scale,
        time_offset=src.time_offset,
        geodetic=src.geodetic and z is None,
        delimiter=src.delimiter,
        comment=src.comment,
        skip_invalid=src.skip_invalid,
        **covariance,
    )


def _side_columns(name: str, src: CsvSource, s: Sensor, folder: Path, columns: list[str], t: np.ndarray) -> np.ndarray:
    """The values of ``columns`` (numbers) row by row, aligned with a series read with times ``t``."""
    side = read_csv(_csv_spec(name, src, s, folder, z=columns, cov=np.ones(len(columns))))
    if side.t.shape != t.shape or not np.array_equal(side.t, t):
        raise ConfigError(
            f"{folder / src.file}: the rows of {', '.join(columns)} do not line up with the reading's "
            "(rows with invalid values were skipped in one but not the other); clean the file or drop skip_invalid"
        )
    return side.z


def _transformed(series: ReadingSeries, s: Sensor, src: CsvSource | None) -> ReadingSeries:
    z, cov = series.z, series.cov
    if src is not None and src.transform is not None:
        A = np.asarray(src.transform, dtype=float)
        z = z @ A.T
        # the covariance of the columns is mapped; one of the reading's size is already the reading's
        if cov.shape[-1] == A.shape[1]:
            cov = A @ cov @ A.T if cov.ndim == 2 else np.einsum("ij,njk,lk->nil", A, cov, A)
        elif cov.shape[-1] != A.shape[0]:
            raise ConfigError(
                f"sensor '{series.sensor}': with a transform the covariance is of the {A.shape[1]} columns or of "
                f"the {A.shape[0]}-value reading, got {cov.shape[-1]} axes"
            )
    D = s.covariance.scale_matrix(cov.shape[-1]) if s.covariance is not None else None
    if D is not None:
        cov = D @ cov @ D if cov.ndim == 2 else np.einsum("ij,njk,kl->nil", D, cov, D)
    if z is series.z and cov is series.cov:
        return series
    return ReadingSeries(series.sensor, series.t, np.ascontiguousarray(z), np.ascontiguousarray(cov), series.source)


def _subset(series: ReadingSeries, keep: np.ndarray, name: str) -> ReadingSeries:
    cov = series.cov[keep] if series.cov.ndim == 3 else series.cov
    return ReadingSeries(name, series.t[keep], series.z[keep], cov, series.source)


def _csv_sensor(name: str, s: Sensor, folder: Path, enu: LocalEnu) -> tuple[list[LogicalSensor], list, dict]:
    src: CsvSource = s.source
    series = read_csv(_csv_spec(name, src, s, folder), enu=enu)
    keep = np.ones(len(series), dtype=bool)
    if src.where:
        values = _side_columns(name, src, s, folder, list(src.where), series.t)
        for k, (col, wanted) in enumerate(src.where.items()):
            try:
                keep &= values[:, k] == float(wanted)
            except ValueError:
                raise ConfigError(f"{folder / src.file}: where {col}: {wanted!r} is not a number") from None
    series = _transformed(series, s, src)
    if s.one_per is None:
        return [LogicalSensor(name, s)], [_subset(series, keep, name) if not keep.all() else series], series.skipped
    keys = _side_columns(name, src, s, folder, [s.one_per.column], series.t)[:, 0]
    wanted = s.one_per.values if s.one_per.values is not None else sorted({_key_name(k) for k in keys[keep]})
    members, streams = [], []
    for value in wanted:
        member = s.one_per.name.format(sensor=name, value=value)
        try:
            mask = keep & (keys == float(value))
        except ValueError:
            raise ConfigError(f"{folder / src.file}: one_per value {value!r} of '{name}' is not a number") from None
        members.append(LogicalSensor(member, s, family=name, key=value))
        streams.append(_subset(series, mask, member))
    return members, streams, series.skipped


def _topic_spec(name: str, s: Sensor) -> TopicSpec:
    src: BagSource = s.source
    c = s.covariance
    return TopicSpec(
        src.topic,
        name,
        s.type,
        covariance=None if c.value is None else np.asarray(c.value, dtype=float),
        prefer_message_covariance=c.message,
        stamp=src.stamp,
        joints=tuple(src.joints),
        joint_signs=src.joint_signs,
    )


def _scaled(stream: Iterable[Reading], scales: dict[str, np.ndarray]) -> Iterator[Reading]:
    for r in stream:
        D = scales.get(r.sensor)
        yield r if D is None else r._replace(cov=D @ r.cov @ D)


def open_sources(config: RoamfreeConfig, log: Path) -> LogSources:
    """The logical sensors and reading streams of ``config`` on ``log`` (module comment)."""
    log = Path(log)
    if not log.exists():
        raise ConfigError(f"{log}: no such log (a bag, or a folder of the configuration's CSV files)")
    bag_sensors = {n: s for n, s in config.sensors.items() if isinstance(s.source, BagSource)}
    folder = log.parent if is_bag(log) and log.is_file() else log
    if bag_sensors and not is_bag(log):
        first = next(iter(bag_sensors))
        raise ConfigError(f"{log}: not a ROS bag, but sensor '{first}' reads topic '{bag_sensors[first].source.topic}'")
    if not bag_sensors and is_bag(log):
        folder = log.parent
    enu = LocalEnu(config.enu_origin)
    sensors: list[LogicalSensor] = []
    csv_streams: dict[str, list] = {}
    skipped: dict = {}
    try:
        for name, s in config.sensors.items():
            if isinstance(s.source, CsvSource):
                members, streams, skip = _csv_sensor(name, s, folder, enu)
                sensors += members
                csv_streams[name] = streams
                if skip:
                    skipped[name] = skip
            else:
                sensors.append(LogicalSensor(name, s))
        bag = None
        if bag_sensors:
            master = config.master
            order = sorted(bag_sensors, key=lambda n: n != master)  # ties: the master first
            bag = BagReader(log, [_topic_spec(n, bag_sensors[n]) for n in order], enu, config.reorder_window)
            for n in order:
                want = bag_sensors[n].source.message
                have = bag.topic_types[bag_sensors[n].source.topic]
                if want is not None and normalize_msgtype(want) != have:
                    raise ConfigError(
                        f"{log}: topic '{bag_sensors[n].source.topic}' (sensor '{n}') is {have}, the configuration "
                        f"says {normalize_msgtype(want)}"
                    )
    except ReadError as e:
        raise ConfigError(str(e)) from None
    streams: list[Iterable[Reading]] = list(csv_streams.pop(config.master, []))  # ties: the master first
    if bag is not None:
        scales = {n: bag_sensors[n].covariance.scale_matrix(_cov_dim(bag_sensors[n])) for n in bag_sensors}
        scales = {n: D for n, D in scales.items() if D is not None}
        stream = bag.readings() if not scales else _scaled(bag.readings(), scales)
        streams.append(_checked(stream, str(log)))
    for members in csv_streams.values():
        streams += members
    retimed = {n: s for n, s in config.sensors.items() if s.time_offset or s.average is not None}
    if retimed:
        members = {m.name: m.config for m in sensors if m.family in retimed or m.name in retimed}
        window = _retime_window(retimed)
        ranks = {m.name: 0 if m.name == config.master else 1 + k for k, m in enumerate(sensors)}
        merged = reorder_within(_retimed(merge_readings(*streams), members), window, rank=lambda r: ranks[r.sensor])
        streams = [merged]
    return LogSources(sensors, streams, bag, enu, folder, skipped)


def _cov_dim(s: Sensor) -> int:
    from .. import _core

    return _core.covariance_dim(s.type, s.spec.reading_dims[0])


def _retimed(stream: Iterable[Reading], sensors: dict) -> Iterator[Reading]:
    """Readings with the sensors' ``time_offset`` added and their ``average`` bins (module
    comment), still to be put back in time order."""
    bins: dict[str, list] = {}

    def flush(name):
        k, readings = bins.pop(name)
        period = sensors[name].average.period
        z = np.mean([r.z for r in readings], axis=0)
        cov = np.mean([r.cov for r in readings], axis=0) / len(readings)
        return Reading(name, k * period, z, cov, readings[0].source)

    for r in stream:
        s = sensors.get(r.sensor)
        if s is None:
            yield r
            continue
        if s.time_offset:
            r = r._replace(t=r.t + s.time_offset)
        if s.average is None:
            yield r
            continue
        period = s.average.period
        k = math.ceil(r.t / period) if s.average_align == "end" else math.floor(r.t / period + 0.5)
        if r.sensor in bins and bins[r.sensor][0] != k:
            yield flush(r.sensor)
        bins.setdefault(r.sensor, [k, []])[1].append(r)
    for name in list(bins):
        yield flush(name)


def _retime_window(sensors: dict) -> float:
    """How far :func:`_retimed` can move a reading in time (s), for the reorder buffer after it."""
    return max([abs(s.time_offset) + (s.average.period if s.average else 0.0) for s in sensors.values()] + [0.0])


def _checked(stream: Iterable[Reading], what: str) -> Iterator[Reading]:
    """A bag's stream with its read errors as :class:`ConfigError` (they surface while replaying)."""
    try:
        yield from stream
    except ReadError as e:
        raise ConfigError(str(e)) from None


def read_ground_truth(gt: GroundTruth, folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,), poses (N, 7)) of a ground-truth file (planar heading → a yaw quaternion)."""
    columns = [gt.x, gt.y] + ([gt.z] if gt.z else []) + ([gt.heading] if gt.heading else []) + list(gt.quaternion or [])
    columns += list(gt.where or {})
    spec = CsvSpec(
        folder / gt.file, "ground truth", time=gt.time, z=columns, cov=np.ones(len(columns)),
        time_scale=gt.time_scale, time_offset=gt.time_offset,
    )  # fmt: skip
    try:
        series = read_csv(spec)
    except ReadError as e:
        raise ConfigError(str(e)) from None
    z = series.z
    keep = np.ones(len(series), dtype=bool)
    for k, wanted in enumerate((gt.where or {}).values()):
        keep &= z[:, len(columns) - len(gt.where) + k] == float(wanted)
    z, t = z[keep], series.t[keep]
    poses = np.zeros((len(t), 7))
    poses[:, 0:2] = z[:, 0:2]
    i = 2
    if gt.z:
        poses[:, 2] = z[:, i]
        i += 1
    if gt.heading:
        poses[:, 3] = np.cos(z[:, i] / 2)
        poses[:, 6] = np.sin(z[:, i] / 2)
    elif gt.quaternion:
        q = z[:, i : i + 4]
        poses[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    else:
        poses[:, 3] = 1.0
    return t, poses


def read_reference_features(ref: ReferenceFeatures, folder: Path) -> dict:
    """Feature key → surveyed position (3,) of a reference file."""
    spec = CsvSpec(
        folder / ref.file, "reference features", time=ref.key, z=list(ref.position), cov=np.ones(len(ref.position))
    )
    try:
        series = read_csv(spec)
    except ReadError as e:
        raise ConfigError(str(e)) from None
    out = {}
    for key, p in zip(series.t, series.z):
        out[_key_name(key)] = np.concatenate([p, np.zeros(3 - len(p))])
    return out
