"""
Bag helpers shared by ``record``, ``plot`` and ``report``: rosbag2 (format 9) through ``rosbags``.

Reading gives per-topic numpy arrays: ``receive_ns`` (the recorder's receive time, the bag
timestamp) for every topic, ``stamp_ns`` (``header.stamp``) for stamped types, and the fields
the tools use (positions, quaternions ``[x, y, z, w]``, twists ``[vx vy vz wx wy wz]``, joint
values, path poses, diagnostic key/values). No ROS installation is needed, only ``rosbags``.

A recording killed with SIGKILL leaves a sqlite3 bag whose last transaction may be open;
:func:`recover` rolls it back and rewrites ``metadata.yaml`` from the database, and
:func:`read_bag` does that on its own when it finds a hot journal.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
import json
import os
from pathlib import Path
import sqlite3

import numpy as np
from sclerp_mpc_ros.core.errors import SclerpMpcError
import yaml

PARAMETERS_KEY = 'sclerp_mpc_ros.parameters'
"""``custom_data`` key of the bag metadata holding the parameter document of the run."""
PARAMETER_FILES_KEY = 'sclerp_mpc_ros.parameter_files'
"""``custom_data`` key: the parameter files that were merged (informative)."""

BAG_VERSION = 9


class BagError(SclerpMpcError):
    """A bag that cannot be read or lacks what a tool needs; the message says what."""


@lru_cache(maxsize=1)
def typestore():
    """Return the ROS 2 Jazzy types of ``rosbags`` (msgdef, RIHS01 hash, CDR)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


# ------------------------------------------------------------------------------------ QoS
def rosbags_qos(profile):
    """Convert an rclpy ``QoSProfile`` to ``rosbags.interfaces.Qos`` (offered profiles)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def enum(kind, policy):
        name = getattr(policy, 'name', str(policy)).upper()
        return kind.__members__.get(name, kind.UNKNOWN)

    def qtime(duration):
        nanoseconds = int(duration.nanoseconds)
        return QosTime(nanoseconds // 10**9, nanoseconds % 10**9)

    return Qos(enum(QosHistory, profile.history), int(profile.depth),
               enum(QosReliability, profile.reliability),
               enum(QosDurability, profile.durability), qtime(profile.deadline),
               qtime(profile.lifespan), enum(QosLiveliness, profile.liveliness),
               qtime(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


# ------------------------------------------------------------------------------- metadata
def metadata_document(writer) -> dict:
    """
    ``metadata.yaml`` of an open ``rosbags.rosbag2.Writer`` as it stands (counts so far).

    The same layout ``Writer.close`` writes; the recorder rewrites it every flush so a bag
    killed before ``close`` still has a complete, valid metadata file.
    """
    from rosbags.rosbag2.metadata import dump_qos_v9
    count = sum(writer.counts.values())
    start = writer.min_timestamp if count else 0
    duration = max(0, writer.max_timestamp - writer.min_timestamp) if count else 0
    name = writer.storage.path.name
    info = {
        'version': writer.version,
        'storage_identifier': writer.storage_plugin.name.lower(),
        'relative_file_paths': [name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': c.topic, 'type': c.msgtype,
                'serialization_format': c.ext.serialization_format,
                'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                'type_description_hash': c.digest},
             'message_count': writer.counts[c.id]}
            for c in writer.connections],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': dict(writer.custom_data) or None,
        'ros_distro': 'rosbags',
    }
    return {'rosbag2_bagfile_information': info}


def write_metadata(path: str | Path, document: dict) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed over the old one)."""
    path = Path(path)
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    os.replace(tmp, path / 'metadata.yaml')


def read_metadata(path: str | Path) -> dict:
    """Return the ``rosbag2_bagfile_information`` mapping of a bag folder."""
    try:
        data = yaml.safe_load((Path(path) / 'metadata.yaml').read_text(encoding='utf-8'))
        return data['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
        raise BagError(f'{path}: no readable metadata.yaml ({error})') from None


def recover(path: str | Path) -> int:
    """
    Make a sqlite3 bag left by a killed recorder readable; returns its message count.

    Opening the database read-write rolls back an unfinished transaction (hot journal); then
    ``metadata.yaml`` is rebuilt from the ``topics`` and ``messages`` tables, keeping the
    recorder's ``custom_data``. Like ``ros2 bag reindex`` for this one case.
    """
    path = Path(path)
    databases = sorted(path.glob('*.db3'))
    if len(databases) != 1:
        raise BagError(f'{path}: expected one .db3 file, found {[d.name for d in databases]}')
    database = databases[0]
    connection = sqlite3.connect(database)
    try:
        topics = connection.execute(
            'SELECT topics.id, name, type, serialization_format, offered_qos_profiles, '
            'type_description_hash, count(messages.id) FROM topics LEFT JOIN messages '
            'ON topics.id = messages.topic_id GROUP BY topics.id ORDER BY topics.id').fetchall()
        first, last, count = connection.execute(
            'SELECT min(timestamp), max(timestamp), count(*) FROM messages').fetchone()
    except sqlite3.DatabaseError as error:
        raise BagError(f'{database}: not a readable rosbag2 database ({error})') from None
    finally:
        connection.close()
    try:
        custom = read_metadata(path).get('custom_data')
    except BagError:
        custom = None
    start, duration = (int(first), int(last - first)) if count else (0, 0)
    info = {
        'version': BAG_VERSION, 'storage_identifier': 'sqlite3',
        'relative_file_paths': [database.name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': int(count),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': kind, 'serialization_format': fmt,
                                'offered_qos_profiles': yaml.safe_load(qos) if qos else [],
                                'type_description_hash': digest},
             'message_count': int(n)}
            for _, name, kind, fmt, qos, digest, n in topics],
        'compression_format': '', 'compression_mode': '',
        'files': [{'path': database.name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': int(count)}],
        'custom_data': custom, 'ros_distro': 'rosbags',
    }
    write_metadata(path, {'rosbag2_bagfile_information': info})
    return int(count)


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
        text = self.custom_data.get(PARAMETERS_KEY)
        if not text:
            return None
        try:
            document = json.loads(text)
            return {node: params.validate_node(node, dict(
                (document.get(node) or {}).get('ros__parameters') or {}))
                for node in params.SCHEMA}
        except (ValueError, params.ParameterError, AttributeError, TypeError):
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
        Topics to read (default: all in the bag).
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
    store = typestore()
    wanted = None if topics is None else set(topics)
    decoded = None if decode is None else set(decode)
    kinds = set(decode_types)
    receive: dict[str, list[int]] = {}
    raw: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections
                           if wanted is None or c.topic in wanted]
            for connection in connections:
                types[connection.topic] = connection.msgtype
                receive.setdefault(connection.topic, [])
                raw.setdefault(connection.topic, [])
            for connection, timestamp, data in reader.messages(connections=connections):
                receive[connection.topic].append(timestamp)
                if ((decoded is None or connection.topic in decoded
                     or connection.msgtype in kinds) and connection.msgtype in store.types):
                    raw[connection.topic].append(
                        store.deserialize_cdr(data, connection.msgtype))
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


def diagnostic_values(data: Bag, key: str, since_ns: int = 0) -> np.ndarray:
    """
    Collect the numeric values of ``key`` in the bag's (decoded) DiagnosticArray messages.

    Only messages received at or after ``since_ns`` count; topic by topic, receive order.
    ``/diagnostics`` repeats the nodes' own statuses once a second and is left out.
    """
    values = []
    for topic in data.topics.values():
        if (topic.msgtype != 'diagnostic_msgs/msg/DiagnosticArray'
                or topic.name == AGGREGATE_DIAGNOSTICS):
            continue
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
