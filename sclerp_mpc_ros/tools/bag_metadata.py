"""
The rosbag2 folder on disk besides its messages: format, QoS, ``metadata.yaml``, recovery.

:data:`BAG_VERSION` is the rosbag2 format the recorder writes; :func:`rosbags_qos` turns an
rclpy QoS profile into the offered profile rosbags stores. :func:`metadata_document` and
:func:`write_metadata` give the recorder a complete ``metadata.yaml`` at every flush;
:func:`read_metadata` reads it back. A recording killed with SIGKILL leaves a sqlite3 bag
whose last transaction may be open: :func:`recover` rolls it back and rewrites
``metadata.yaml`` from the database. :class:`BagError` is the bag tools' error. Imports no
rclpy, only ``rosbags`` (inside the functions).
"""
from __future__ import annotations

import os
from pathlib import Path
import sqlite3

from sclerp_mpc_ros.core.errors import SclerpMpcError
import yaml

BAG_VERSION = 9


class BagError(SclerpMpcError):
    """A bag that cannot be read or lacks what a tool needs; the message says what."""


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


_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
"""libyaml's emitter when PyYAML has it: 30 ms of pure-Python dumping per flush (the GIL held,
the recorder's executor stalled) become about 7 ms."""


def write_metadata(path: str | Path, document: dict) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed over the old one)."""
    path = Path(path)
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(yaml.dump(document, Dumper=_DUMPER, sort_keys=False), encoding='utf-8')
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
