"""Readings from ROS bags: ROS 1 ``.bag``, ROS 2 ``.db3`` (sqlite3) and ``.mcap``, through
``rosbags`` (no ROS installation).

A :class:`BagReader` is given the bag and one :class:`~roamfree.io.ros_messages.TopicSpec` per
topic to read. On construction it opens the bag and checks that every topic is there with a
message type that converts to the sensor type asked for (else one :class:`ReadError` line with
the bag, the topic and the topics present with their types). :meth:`BagReader.readings` then
reads the bag once, in its storage (receive-time) order, converts each message
(:mod:`roamfree.io.ros_messages`) and yields the readings in time-stamp order: header stamps
differ from receive times by each driver's latency, so the readings pass a reorder buffer of
``reorder_window`` seconds (:func:`~roamfree.io.readings.reorder_within`; equal stamps come in
the order of the topic list). Memory is the window's readings, whatever the bag's length.

A ROS 2 bag is its directory (with ``metadata.yaml``) or a bare ``.db3`` / ``.mcap`` file; a
ROS 1 bag may be split into several ``.bag`` files, given as a list. Message definitions come
from the bag; a bag without them is read with the standard ROS 1 Noetic / ROS 2 Humble types.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

from .errors import ReadError
from .geodesy import GeodeticPoint, LocalEnu
from .readings import Reading, reorder_within
from .ros_messages import normalize_msgtype
from .ros_topics import MessageConverter, TopicCounts, TopicSpec


def _paths(path: str | Path | Sequence[str | Path]) -> list[Path]:
    if isinstance(path, (str, Path)):
        return [Path(path)]
    return [Path(p) for p in path]


def _rosbags():
    """rosbags, imported on first use (it is only needed for bags, and needs Python ≥ 3.10)."""
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError as e:
        raise ReadError(f"reading ROS bags needs the rosbags package >= 0.10 (pip install rosbags): {e}") from None
    return AnyReader, AnyReaderError, Stores, get_typestore


def _open(paths: list[Path]):
    """An open rosbags ``AnyReader`` on ``paths``."""
    AnyReader, AnyReaderError, Stores, get_typestore = _rosbags()
    name = ", ".join(str(p) for p in paths)
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise ReadError(f"{missing[0]}: no such bag")
    ros1 = all(p.suffix == ".bag" for p in paths)
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader(paths, default_typestore=store)
        reader.open()
    except (AnyReaderError, OSError, ValueError) as e:
        raise ReadError(f"{name}: cannot read the bag ({e})") from None
    return reader


def bag_topics(path: str | Path | Sequence[str | Path]) -> dict[str, tuple[str, int]]:
    """Topic → (message type ``pkg/msg/Name``, message count) of a bag."""
    reader = _open(_paths(path))
    try:
        return {name: (normalize_msgtype(info.msgtype or "?"), info.msgcount) for name, info in reader.topics.items()}
    finally:
        reader.close()


class BagReader:
    """The readings of some topics of a bag, in time order (module comment).

    ``path``: the bag (see module comment). ``topics``: one :class:`TopicSpec` per topic (a
    topic may appear more than once, e.g. an IMU's gyroscope and accelerometer). ``enu_origin``:
    the local ENU origin (latitude, longitude in degrees, altitude in metres) of ``NavSatFix``
    readings, or ``None`` for the first valid fix; or a :class:`LocalEnu` to share with other
    readers. ``reorder_window``: the largest time-stamp disorder (s) in the bag's storage order.
    """

    def __init__(
        self,
        path: str | Path | Sequence[str | Path],
        topics: Sequence[TopicSpec],
        enu_origin: LocalEnu | GeodeticPoint | tuple[float, float, float] | None = None,
        reorder_window: float = 2.0,
    ):
        self.paths = _paths(path)
        self.name = ", ".join(str(p) for p in self.paths)
        if not topics:
            raise ReadError(f"{self.name}: no topics to read")
        self.specs = list(topics)
        self.enu = enu_origin if isinstance(enu_origin, LocalEnu) else LocalEnu(enu_origin)
        if not reorder_window >= 0.0:
            raise ReadError(f"{self.name}: reorder_window must be a non-negative number of seconds")
        self.reorder_window = float(reorder_window)
        reader = _open(self.paths)
        try:
            present = {name: normalize_msgtype(info.msgtype or "?") for name, info in reader.topics.items()}
        finally:
            reader.close()
        #: topic → message type (``pkg/msg/Name``) of every topic in the bag
        self.topic_types = present
        listing = ", ".join(f"{n} [{t}]" for n, t in sorted(present.items())) or "none"
        self._converters: list[MessageConverter] = []
        for spec in self.specs:
            if spec.topic not in present:
                raise ReadError(f"{self.name}: no topic '{spec.topic}' (sensor '{spec.sensor}'; topics: {listing})")
            self._converters.append(MessageConverter(spec, present[spec.topic], self.enu, where=f"{self.name}: "))

    @property
    def counts(self) -> dict[str, TopicCounts]:
        """Per sensor (``TopicSpec.sensor``, or ``sensor@topic`` if a sensor reads several topics):
        messages read, readings made, skipped messages by reason, frames seen."""
        out: dict[str, TopicCounts] = {}
        sensors = [c.spec.sensor for c in self._converters]
        for conv in self._converters:
            key = conv.spec.sensor if sensors.count(conv.spec.sensor) == 1 else f"{conv.spec.sensor}@{conv.spec.topic}"
            out[key] = conv.counts
        return out

    @property
    def origin(self) -> GeodeticPoint | None:
        """The ENU origin of ``NavSatFix`` readings (after the first fix, if it was not given)."""
        return self.enu.origin

    def readings(self) -> Iterator[Reading]:
        """All readings of the configured topics, in time-stamp order, read lazily. Counts start
        again at zero at every call."""
        for conv in self._converters:
            conv.counts = TopicCounts()
        # equal stamps: the order of the topic list (a reading's sensor and source name its spec)
        ranks = {(conv.spec.sensor, conv.spec.topic): k for k, conv in enumerate(self._converters)}
        return reorder_within(
            self._converted(),
            self.reorder_window,
            what=self.name,
            rank=lambda r: ranks[(r.sensor, r.source)],
        )

    def __iter__(self) -> Iterator[Reading]:
        return self.readings()

    def _converted(self) -> Iterator[Reading]:
        AnyReaderError = _rosbags()[1]
        reader = _open(self.paths)
        try:
            by_topic: dict[str, list[MessageConverter]] = {}
            for conv in self._converters:
                by_topic.setdefault(conv.spec.topic, []).append(conv)
            connections = [c for c in reader.connections if c.topic in by_topic]
            for connection, receive_ns, raw in reader.messages(connections=connections):
                try:
                    msg = reader.deserialize(raw, connection.msgtype)
                except AnyReaderError as e:
                    raise ReadError(f"{self.name}: topic {connection.topic}: cannot decode a message ({e})") from None
                for conv in by_topic[connection.topic]:
                    reading = conv.convert(msg, receive_ns)
                    if reading is not None:
                        yield reading
        finally:
            reader.close()
