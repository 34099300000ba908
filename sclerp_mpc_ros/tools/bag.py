"""
Bag helpers shared by ``record``, ``plot`` and ``report``: rosbag2 (format 9) through ``rosbags``.

Reading gives per-topic numpy arrays: ``receive_ns`` (the recorder's receive time, the bag
timestamp) for every topic, ``stamp_ns`` (``header.stamp``) for stamped types, and the fields
the tools use (positions, quaternions ``[x, y, z, w]``, twists ``[vx vy vz wx wy wz]``, joint
values, path poses, diagnostic key/values). No ROS installation is needed, only ``rosbags``.
Also the run's parameters, stream rates and diagnostic values read from a bag.

``metadata.yaml``, QoS conversion and the recovery of a bag left by a killed recorder are in
``bag_metadata``; :func:`read_bag` calls its ``recover`` on its own when it finds a hot
journal or no ``metadata.yaml``.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
import json
from pathlib import Path

import numpy as np
from sclerp_mpc_ros.tools.bag_metadata import BagError, read_metadata, recover

PARAMETERS_KEY = 'sclerp_mpc_ros.parameters'
"""``custom_data`` key of the bag metadata holding the parameter document of the run."""
PARAMETER_FILES_KEY = 'sclerp_mpc_ros.parameter_files'
"""``custom_data`` key: the parameter files that were merged (informative)."""
NAMESPACE_KEY = 'sclerp_mpc_ros.namespace'
"""``custom_data`` key of the namespace the cascade ran in (``/``: the root). The bag keeps
the full topic names (``/left/joint_states``, as ``ros2 bag play`` republishes them);
:func:`read_bag` names the topics as in the root namespace (``topics.TOPIC_TYPES``)."""


@lru_cache(maxsize=1)
def typestore():
    """Return the ROS 2 Jazzy types of ``rosbags`` (msgdef, RIHS01 hash, CDR)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


# ---------------------------------------------------------------------------------- data
@dataclass
class Topic:
    """
    The messages of one topic as arrays, in bag (receive time) order.

    ``fields`` holds, depending on the type: ``position`` (N, 3) and ``orientation`` (N, 4,
    ``[x, y, z, w]``) for PoseStamped; ``twist`` (N, 6) for TwistStamped; ``position``,
    ``velocity``, ``effort`` (N, joints) for JointState (when every message has the same
    size). ``poses`` lists, for PoseArray, one (M, 7) array ``[x y z qx qy qz qw]`` per
    message; ``diagnostics``, for DiagnosticArray, one ``{status name: {key: value}}`` per
    message; ``frame_ids`` the ``header.frame_id`` of each message.
    """

    name: str
    msgtype: str
    receive_ns: np.ndarray
    stamp_ns: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    poses: list[np.ndarray] = field(default_factory=list)
    diagnostics: list[dict[str, dict[str, str]]] = field(default_factory=list)
    frame_ids: list[str] = field(default_factory=list)
    joint_names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.receive_ns)


@dataclass
class Bag:
    """A read bag: its topics (only those with messages or asked for), metadata, start."""

    path: Path
    topics: dict[str, Topic]
    metadata: dict
    start_ns: int

    def topic(self, name: str) -> Topic | None:
        """Return the topic, or None when the bag has no message on it."""
        topic = self.topics.get(name)
        return topic if topic is not None and len(topic) else None

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of the metadata (empty when none)."""
        return dict(self.metadata.get('custom_data') or {})

    def parameters(self) -> dict[str, dict] | None:
        """
        Return the run's parameters ``{node: {name: value}}`` stored by the recorder.

        Validated against the schema (missing ones take defaults); None when the bag has
        none or they are invalid.
        """
        from sclerp_mpc_ros.core import params
        from sclerp_mpc_ros.core.parameter_schema import ParameterError, SCHEMA
        text = self.custom_data.get(PARAMETERS_KEY)
        if not text:
            return None
        try:
            document = json.loads(text)
            return {node: params.validate_node(node, dict(
                (document.get(node) or {}).get('ros__parameters') or {}))
                for node in SCHEMA}
        except (ValueError, ParameterError, AttributeError, TypeError):
            return None


def _stamp(header) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _decode(name: str, msgtype: str, receive: list[int], messages: list) -> Topic:
    topic = Topic(name=name, msgtype=msgtype, receive_ns=np.asarray(receive, dtype=np.int64))
    if not messages:
        return topic
    first = messages[0]
    if hasattr(first, 'header'):
        topic.stamp_ns = np.array([_stamp(m.header) for m in messages], dtype=np.int64)
        topic.frame_ids = [m.header.frame_id for m in messages]
    if msgtype == 'geometry_msgs/msg/PoseStamped':
        topic.fields['position'] = np.array(
            [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in messages])
        topic.fields['orientation'] = np.array(
            [(m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
              m.pose.orientation.w) for m in messages])
    elif msgtype == 'geometry_msgs/msg/TwistStamped':
        topic.fields['twist'] = np.array(
            [(m.twist.linear.x, m.twist.linear.y, m.twist.linear.z, m.twist.angular.x,
              m.twist.angular.y, m.twist.angular.z) for m in messages])
    elif msgtype == 'sensor_msgs/msg/JointState':
        topic.joint_names = list(first.name)
        for key in ('position', 'velocity', 'effort'):
            sizes = {len(getattr(m, key)) for m in messages}
            if len(sizes) == 1 and sizes != {0}:
                topic.fields[key] = np.array([np.asarray(getattr(m, key), dtype=float)
                                              for m in messages])
    elif msgtype == 'geometry_msgs/msg/PoseArray':
        topic.poses = [np.array([(p.position.x, p.position.y, p.position.z, p.orientation.x,
                                  p.orientation.y, p.orientation.z, p.orientation.w)
                                 for p in m.poses]).reshape(-1, 7) for m in messages]
    elif msgtype == 'diagnostic_msgs/msg/DiagnosticArray':
        topic.diagnostics = [{s.name: {kv.key: kv.value for kv in s.values} for s in m.status}
                             for m in messages]
    return topic


def read_bag(path: str | Path, topics: Iterable[str] | None = None,
             decode: Iterable[str] | None = None,
             decode_types: Iterable[str] = ()) -> Bag:
    """
    Read a rosbag2 folder (sqlite3 or mcap) into :class:`Topic` arrays.

    Parameters
    ----------
    path
        The bag folder.
    topics
        Topics to read (default: all in the bag), named as in the root namespace: a bag
        recorded in a namespace (:data:`NAMESPACE_KEY`) has its prefix taken off.
    decode
        Topics whose messages are deserialised into fields (default: all read topics);
        the others get receive times only, which is much faster for 1 kHz streams.
    decode_types
        Message types deserialised whatever their topic (e.g. every DiagnosticArray).

    """
    import apsw
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path} is not a bag folder')
    if any(path.glob('*.db3-journal')) or not (path / 'metadata.yaml').is_file():
        if any(path.glob('*.db3')):
            recover(path)
        elif any(path.glob('*.mcap')):
            raise BagError(f'{path}: the mcap recording was not closed (killed?): it has no '
                           'summary nor metadata.yaml; rosbags cannot read it (the mcap '
                           'CLI `mcap recover` may rebuild it)')
    metadata = read_metadata(path)
    prefix = (metadata.get('custom_data') or {}).get(NAMESPACE_KEY, '/').rstrip('/') + '/'

    def root_name(topic: str) -> str:
        return topic[len(prefix) - 1:] if prefix != '/' and topic.startswith(prefix) else topic
    store = typestore()
    wanted = None if topics is None else set(topics)
    decoded = None if decode is None else set(decode)
    kinds = set(decode_types)
    receive: dict[str, list[int]] = {}
    raw: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with Reader(path) as reader:
            names = {c.id: root_name(c.topic) for c in reader.connections}
            connections = [c for c in reader.connections
                           if wanted is None or names[c.id] in wanted]
            for connection in connections:
                name = names[connection.id]
                types[name] = connection.msgtype
                receive.setdefault(name, [])
                raw.setdefault(name, [])
            for connection, timestamp, data in reader.messages(connections=connections):
                name = names[connection.id]
                receive[name].append(timestamp)
                if ((decoded is None or name in decoded
                     or connection.msgtype in kinds) and connection.msgtype in store.types):
                    raw[name].append(store.deserialize_cdr(data, connection.msgtype))
            start = reader.start_time if reader.message_count else 0
    except (ReaderError, KeyError, ValueError, OSError, apsw.Error) as error:
        raise BagError(f'{path}: cannot read bag ({error!r})') from None
    result = {name: _decode(name, types[name], receive[name], raw[name]) for name in types}
    for name in wanted or ():
        result.setdefault(name, Topic(name=name, msgtype='',
                                      receive_ns=np.zeros(0, dtype=np.int64)))
    return Bag(path=path, topics=result, metadata=metadata, start_ns=int(start))


# --------------------------------------------------------------------------------- rates
def period_statistics(receive_ns) -> dict[str, float]:
    """
    Rate and jitter of a stream.

    ``rate_hz`` (messages per second over the span), ``count`` and the ``p50``/``p99``/
    ``max`` of consecutive receive-time differences in microseconds.
    """
    from sclerp_mpc_ros.core.metrics import percentiles_us
    stamps = np.asarray(receive_ns, dtype=np.int64)
    figures = {'count': int(stamps.size)}
    if stamps.size < 2:
        figures.update(rate_hz=float('nan'), **percentiles_us([]))
        return figures
    span = (stamps[-1] - stamps[0]) * 1e-9
    figures['rate_hz'] = float((stamps.size - 1) / span) if span > 0 else float('nan')
    figures.update(percentiles_us(np.diff(stamps) * 1e-9))
    return figures


def uniform_times(topic: Topic) -> np.ndarray:
    """Sample times [ns] of a topic: ``header.stamp`` when set, else the receive time."""
    if topic.stamp_ns is not None and np.all(topic.stamp_ns > 0):
        return topic.stamp_ns
    return topic.receive_ns


def parameter_document_text(values: Mapping[str, Mapping]) -> str:
    """Serialise ``values`` for :data:`PARAMETERS_KEY`: the ROS parameter document as JSON."""
    from sclerp_mpc_ros.core import params
    return json.dumps(params.to_parameter_document(values), separators=(',', ':'))


def run_parameters(data: Bag, files: Iterable[str | Path] | None = None) -> tuple[dict, str]:
    """
    Return the parameters a bag's run used and where they came from.

    ``files`` given: the installed config merged with them (the user says what ran);
    else the parameters recorded in the bag; else the installed config alone.
    """
    from sclerp_mpc_ros.core import params
    files = list(files or [])
    if files:
        return params.load_parameters(files), 'installed config + ' + ', '.join(map(str, files))
    recorded = data.parameters()
    if recorded is not None:
        return recorded, 'recorded in the bag'
    return params.load_parameters([]), f'{params.default_config_path()} (none in the bag)'


AGGREGATE_DIAGNOSTICS = '/diagnostics'
"""The standard diagnostics topic (nodes.topics.DIAGNOSTICS; this module imports no rclpy)."""


STATUS_CHANGED_KEY = 'changed_ns'
"""Status value: when the status code last changed [ns] (nodes.diagnostics.CHANGED_KEY)."""


def _status_topics(data: Bag) -> Iterable[Topic]:
    """Yield the nodes' own status topics (``/diagnostics``, which repeats them, left out)."""
    return (topic for topic in data.topics.values()
            if topic.msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
            and topic.name != AGGREGATE_DIAGNOSTICS)


def first_status_ns(data: Bag, name: str, status: str) -> int | None:
    """
    Receive time [ns] of the first status of node ``name`` whose ``status`` key is ``status``.

    Read from the nodes' status topics (``/diagnostics``, which repeats them, left out);
    None when the bag has none. E.g. the controller's first ``STOPPING``: the stop began.
    """
    found = [int(receive) for topic in _status_topics(data) if topic.diagnostics
             for receive, message in zip(topic.receive_ns, topic.diagnostics)
             if message.get(name, {}).get('status') == status]
    return min(found) if found else None


def status_change_latencies(data: Bag) -> StatusChanges:
    """:func:`change_latencies` of the statuses in a bag, at the recorder's receive times."""
    return change_latencies((receive, stamp, message) for topic in _status_topics(data)
                            if topic.diagnostics   # a topic with no message has no stamps
                            for receive, stamp, message in zip(topic.receive_ns, topic.stamp_ns,
                                                               topic.diagnostics))


@dataclass(frozen=True)
class StatusChanges:
    """
    The status changes a subscriber saw, per status name (node).

    Attributes
    ----------
    latency
        ``{name: latencies [s]}``: receive time minus ``changed_ns`` of each change.
    replayed
        ``{name: count}``: changes left out because they were sent before the subscriber had
        heard anything of that status (a latched history replayed when it matched late).
    changed_ns
        ``{name: changed_ns [ns]}``: when each change of ``latency`` was decided (its node's
        clock), in the same order: the change was on its way from then to the receive time.

    """

    latency: dict[str, np.ndarray]
    replayed: dict[str, int]
    changed_ns: dict[str, np.ndarray]


def change_latencies(received: Iterable[tuple[int, int, Mapping[str, Mapping[str, str]]]]
                     ) -> StatusChanges:
    """
    Latency [s] of each status change on the wire, per status name (node).

    ``received``: ``(receive time [ns], header stamp [ns], {status name: {key: value}})`` per
    message, in the order a subscriber took them. A status whose ``changed_ns`` differs from
    the one before of the same name carries a change; its latency is the receive time minus
    ``changed_ns``, so it includes the time a node held the change back, any lost message (the
    change comes with the next) and the subscriber's own lag. The first status of a name is
    left out: the subscriber did not see what came before. So is a change sent (stamped)
    before the first status of its name was received: the subscriber was not matched with the
    publisher when it went on the wire, and got it as part of a transient-local history at a
    late match (the planner's WAITING then READY, received together a second after READY).
    A change after a stall of a subscriber that had received that status before still
    counts, whole. A subscriber that lags from its very first message (a recorder working
    off a backlog) cannot tell its backlog from a replay: those changes are counted apart
    too, so a large ``replayed`` count means such a lag.
    """
    changes: dict[str, list[float]] = {}
    moments: dict[str, list[int]] = {}
    replayed: dict[str, int] = {}
    last: dict[str, str] = {}
    first_receive: dict[str, int] = {}
    for receive, stamp, message in received:
        for name, status in message.items():
            changed = status.get(STATUS_CHANGED_KEY)
            if changed is None:
                continue
            seen, when = changes.setdefault(name, []), moments.setdefault(name, [])
            first = first_receive.setdefault(name, int(receive))
            if name in last and changed != last[name]:
                if int(stamp) < first:
                    replayed[name] = replayed.get(name, 0) + 1
                else:
                    seen.append((int(receive) - int(changed)) * 1e-9)
                    when.append(int(changed))
            last[name] = changed
    return StatusChanges(latency={name: np.asarray(values, dtype=float)
                                  for name, values in changes.items()}, replayed=replayed,
                         changed_ns={name: np.asarray(values, dtype=np.int64)
                                     for name, values in moments.items()})


def diagnostic_values(data: Bag, key: str, since_ns: int = 0) -> np.ndarray:
    """
    Collect the numeric values of ``key`` in the bag's (decoded) DiagnosticArray messages.

    Only messages received at or after ``since_ns`` count; topic by topic, receive order.
    ``/diagnostics`` repeats the nodes' own statuses once a second and is left out.
    """
    values = []
    for topic in _status_topics(data):
        for receive, message in zip(topic.receive_ns, topic.diagnostics):
            if receive < since_ns:
                continue
            for status in message.values():
                if key in status:
                    try:
                        values.append(float(status[key]))
                    except ValueError:
                        pass
    return np.asarray(values, dtype=float)
