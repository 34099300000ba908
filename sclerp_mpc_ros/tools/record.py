"""
``sclerp-mpc record DIR``: a rosbag2 (format 9) of the cascade's topics, without rosbag2.

The receiving thread takes the serialised (CDR) messages of raw subscriptions with their
reception time, the middleware's as ``ros2 bag record`` takes it
(:mod:`~sclerp_mpc_ros.tools.subscription_taker`), and hands them to a queue; a writer thread
owns the ``rosbags`` Writer, so the receiving thread does no I/O. Storage
``sqlite3`` (default) commits and rewrites ``metadata.yaml`` every ``--flush-period``
seconds, so a recorder killed with SIGKILL leaves a readable bag up to the last flush;
``mcap`` is only complete after a clean stop (see docs/tools.md). SIGINT and SIGTERM stop
the recording: what DDS has already delivered is still written (``_drain``), then the bag is
closed. Gaps are reported (``tools/stream_gaps.py``): holes in the header stamps of the
streams, each of 50 ms or more as it is written, and a summary per topic at the end.

The receiving threads run at ``SCHED_FIFO`` 1 by default (``--priority``, 0: normal
scheduling): a starved recorder stops the publishers of the cascade (:data:`PRIORITY`),
and a busy writer thread hands them the GIL within :data:`SWITCH_INTERVAL`. The DDS
threads that take the samples in and stamp their reception, the bag's times, run at 4
(:data:`RECEPTION_PRIORITY`).

Exit status: 0 bag closed, 1 recording failed, 2 bad arguments (DIR exists, unknown topic).
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import queue
import signal
import sys
import threading
import time

from sclerp_mpc_ros import scheduling
from sclerp_mpc_ros.scheduling import raise_priority
from sclerp_mpc_ros.tools.common import add_namespace_argument, EXIT_BAD_INPUT, EXIT_FAILED
from sclerp_mpc_ros.tools.common import EXIT_OK, positive_float, tool_main
from sclerp_mpc_ros.tools.stream_gaps import header_stamp_ns, REPORTED_HOLE, StreamGaps

PRIORITY = 1
"""Default ``SCHED_FIFO`` priority of the recorder's receiving threads (``--priority``).

Below the arm (10), the controller (5) and the MPC (3), above every normal process. A
recorder at the normal priority on a busy machine is starved by the 1 kHz pair; given a
shared-memory profile (its default has no such port: middleware), it then answers late when
a publisher opens its shared-memory port (Fast DDS's health check sleeps a
third of the port's timeout, and every publisher of that process waits: docs/nodes.md,
"Middleware"), and its receive times, the bag's, carry its own scheduling.

Below the MPC although this thread holds locks that the reception threads wait for (the wait
set's, the readers'), so that the MPC's step preempting it can hold up their stamping: at 4
that inversion went, but the MPC's solve time in the node rose (p99 by 76-488 µs in 3
pairs) and the bag's periods did not measurably improve (docs/tools.md, "record")."""
RECEPTION_PRIORITY = 4
"""
``SCHED_FIFO`` priority of the DDS reception threads (``scheduling.RECEPTION_THREAD``; the
other DDS threads stay at ``--priority``).

They stamp each sample's reception, the bag's time: above the MPC (3), whose step preempted
them at the recorder's priority (1), below the controller (5). Their work is a few
microseconds a message. In 16 pairs of demos interleaved, the /joint_velocity_command
receive period p99 was 1.29-2.05 ms with them at 4 against 1.91-4.60 ms at 1, lower in
every pair; the arm's own figures the same (docs/tools.md, "record")."""
SUBSCRIBER_DEPTH = 1000
"""History of the recorder's subscriptions: a burst at 1 kHz is queued, not dropped."""
SPIN_TIMEOUT = 0.05
"""Longest wait [s] for a message before the stop flag and the duration are checked."""
DRAIN_QUIET = 0.2
"""A stopped recorder closes the bag once no message came for this long [s] ..."""
DRAIN_TIMEOUT = 2.0
"""... or after this long [s] at most (a live stream keeps coming)."""
SWITCH_INTERVAL = 2e-4
"""The recorder's GIL switch interval [s] (``sys.setswitchinterval``; Python's default 5e-3).

The writer thread runs Python (rosbags' ``write``) for as long as its queue holds messages;
a message that arrives meanwhile wakes the receiving thread, which waits for the GIL until
the writer drops it: at the latest after the switch interval. (The bag's times are the
middleware's now, so the wait only delays the take.) With the default, the bag's receive
times, taken in a callback then, carried that wait: 29 and 34 receive periods over 5 ms
(5.1-7.5 ms but for one Fast DDS stop) on each of /joint_states and /joint_velocity_command
in two demos, receive - stamp p99 1.6-2.7 ms; with 0.2 ms, 3 and 0 over 5 ms (none in
5-8 ms), p99 0.1-0.6 ms (docs/tools.md, "record")."""


def subscriber_qos(offered):
    """
    Return the recorder's QoS for a publisher offering ``offered``.

    The same reliability and durability (a transient-local subscriber gets the latched
    path), a deep history.
    """
    from rclpy.qos import HistoryPolicy, QoSProfile
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=max(SUBSCRIBER_DEPTH, offered.depth),
                      reliability=offered.reliability, durability=offered.durability)


def reception_priority(priority: int) -> int:
    """``SCHED_FIFO`` priority of the reception threads for ``--priority`` (0: normal)."""
    return 0 if priority == 0 else max(priority, RECEPTION_PRIORITY)


def raise_reception_threads(priority: int) -> None:
    """
    Raise the DDS reception threads to :func:`reception_priority` of ``priority``.

    Called once they exist (after the node is created). Says so on stderr when there is none
    (another middleware than Fast DDS) or the permission is missing.
    """
    realtime = reception_priority(priority)
    if realtime == priority:   # 0, or they inherited it already
        return
    refusal = scheduling.reception_threads_refusal(realtime)
    if refusal is not None:
        print(f"warning: {refusal}: the bag's receive times carry the receiving threads' "
              'priority', file=sys.stderr)


def fifo_priority(text: str) -> int:
    """Parse ``--priority``: an integer from 0 (normal scheduling) to 99."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f'must be an integer from 0 to 99, got {text!r}')
    return value


def message_class(msgtype: str):
    """Import the Python class of ``pkg/msg/Type`` (type support of a raw subscription)."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class _Stop:
    """Set by SIGINT/SIGTERM; the main loop polls it."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum, _frame) -> None:
        self.signal = signum


class BagWriterThread(threading.Thread):
    """
    Owns the rosbags Writer (sqlite3 connections are bound to their thread).

    Takes ``(connection index, receive ns, bytes)`` from :attr:`inbox`; ``None`` ends it.
    Every ``flush_period`` it commits (sqlite3) or closes the pending chunk (mcap) and, for
    sqlite3, rewrites ``metadata.yaml``. :attr:`gaps` watches the header stamps of what it
    writes, one :class:`StreamGaps` per topic (``streams``: which topics are periodic).
    """

    def __init__(self, path: Path, storage: str, topics: list[tuple[str, str, object]],
                 custom_data: dict[str, str], flush_period: float,
                 streams: list[bool]) -> None:
        super().__init__(name='bag-writer', daemon=True)
        self.path, self.storage_name = path, storage
        self.topics, self.custom_data = topics, custom_data
        self.flush_period = flush_period
        self.gaps = [StreamGaps(stream) for stream in streams]
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.opened = threading.Event()
        self.error: BaseException | None = None
        self.counts: dict[str, int] = {}
        self.writer = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as error:  # noqa: BLE001 - reported by the main thread
            self.error = error
            self.opened.set()

    def _open(self):
        from rosbags.rosbag2 import StoragePlugin, Writer

        from sclerp_mpc_ros.nodes import topics
        from sclerp_mpc_ros.tools import bag, bag_metadata
        plugin = StoragePlugin.MCAP if self.storage_name == 'mcap' else StoragePlugin.SQLITE3
        writer = Writer(self.path, version=bag_metadata.BAG_VERSION, storage_plugin=plugin)
        writer.open()
        connections = [writer.add_connection(
            topic, msgtype, typestore=bag.typestore(), serialization_format='cdr',
            offered_qos_profiles=[bag_metadata.rosbags_qos(topics.offered_qos(qos))])
            for topic, msgtype, qos in self.topics]
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        if self.storage_name == 'sqlite3':
            # Large page cache: a transaction is never spilled into the file before commit.
            writer.storage.conn.execute('PRAGMA cache_size=-65536')
        return writer, connections

    def _flush(self, writer) -> None:
        from sclerp_mpc_ros.tools import bag_metadata
        if self.storage_name == 'sqlite3':
            writer.storage.conn.commit()
            bag_metadata.write_metadata(self.path, bag_metadata.metadata_document(writer))
        elif writer.storage.chunk.bio.tell():
            writer.storage.close_chunk()
            writer.storage.bio.flush()

    def _run(self) -> None:
        writer, connections = self._open()
        self.writer = writer
        try:
            self._flush(writer)
            self.opened.set()
            began = time.monotonic()
            next_flush = began + self.flush_period
            running = True
            while running:
                try:
                    item = self.inbox.get(timeout=max(0.0, next_flush - time.monotonic()))
                except queue.Empty:
                    item = ()
                while item is not None:
                    if item:
                        index, stamp, data = item
                        connection = connections[index]
                        if not writer.counts[connection.id]:
                            print(f'first message on {connection.topic} after '
                                  f'{time.monotonic() - began:.2f} s', flush=True)
                        writer.write(connection, stamp, data)
                        hole = self.gaps[index].stamp(header_stamp_ns(data))
                        if hole is not None and hole >= REPORTED_HOLE:
                            print(f'hole of {1e3 * hole:.1f} ms in the header stamps of '
                                  f'{connection.topic}', flush=True)
                    if time.monotonic() >= next_flush:
                        break  # a busy queue does not postpone the flush
                    try:
                        item = self.inbox.get_nowait()
                    except queue.Empty:
                        break
                if item is None:
                    running = False
                if time.monotonic() >= next_flush:
                    self._flush(writer)
                    next_flush = time.monotonic() + self.flush_period
        finally:
            self.counts = {c.topic: writer.counts[c.id] for c in connections}
            writer.close()


def _parse_topics(names: list[str] | None, namespace: str = ''):
    """
    Return ``(full name, type, QoS)`` of the topics to record, in ``namespace``.

    ``names`` are the cascade's names in the root namespace (``topics.TOPIC_TYPES``).
    """
    from sclerp_mpc_ros.nodes import topics
    names = names or list(topics.TOPIC_TYPES)
    unknown = [name for name in names if name not in topics.TOPIC_TYPES]
    if unknown:
        raise ValueError(f'unknown topics {unknown}; known: {sorted(topics.TOPIC_TYPES)}')
    return [(topics.in_namespace(name, namespace), *topics.TOPIC_TYPES[name])
            for name in dict.fromkeys(names)]


def command_record(args) -> int:
    """Record until SIGINT/SIGTERM (or ``--duration``); print the counts; close the bag."""
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.tools import bag
    path = Path(args.dir)
    if path.exists():
        print(f'error: {path} exists already; record writes a new bag folder', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        selected = _parse_topics(args.topics, args.namespace)
        values = params.load_parameters(args.params or [])
    except (ValueError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    custom = {bag.NAMESPACE_KEY: args.namespace or '/',
              bag.PARAMETERS_KEY: bag.parameter_document_text(values),
              bag.PARAMETER_FILES_KEY: ', '.join(
                  [str(params.default_config_path()), *map(str, args.params or [])])}

    from sclerp_mpc_ros.nodes import topics
    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    thread = BagWriterThread(path, args.storage, selected, custom, args.flush_period,
                             [qos == topics.CONTROL_QOS for _, _, qos in selected])
    thread.start()
    thread.opened.wait()
    if thread.error is not None:
        for s, handler in previous.items():
            signal.signal(s, handler)
        print(f'error: cannot open bag {path}: {thread.error}', file=sys.stderr)
        return EXIT_FAILED
    # after the writer thread started (its disk I/O stays at the normal priority), before
    # rclpy.init: the receiving thread and the DDS threads get it
    refused = raise_priority(args.priority)
    sys.setswitchinterval(SWITCH_INTERVAL)
    if refused:
        print(f'warning: {refused}; recording at the normal priority', file=sys.stderr)
    try:
        failed = _spin(args, selected, thread, stop, 0 if refused else args.priority)
    finally:
        backlog = thread.inbox.qsize()
        if backlog:
            print(f'writing the {backlog} messages still queued', flush=True)
        thread.inbox.put(None)
        thread.join()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if thread.error is not None:
        print(f'error: recording failed: {thread.error!r}', file=sys.stderr)
        return EXIT_FAILED
    total = sum(thread.counts.values())
    reason = (f'stopped by {signal.Signals(stop.signal).name}' if stop.signal
              else 'duration elapsed' if not failed else 'failed')
    print(f'recording {reason}: {total} messages in {path}', flush=True)
    for topic, count in thread.counts.items():
        print(f'  {topic}: {count}', flush=True)
    print('gaps (holes in the header stamps of a stream):', flush=True)
    for (topic, _, _), gaps in zip(selected, thread.gaps):
        print(f'  {topic}: {gaps.summary()}', flush=True)
    return EXIT_FAILED if failed else EXIT_OK


def _spin(args, selected, thread: BagWriterThread, stop: _Stop, priority: int) -> bool:
    """
    Subscribe and take messages until stopped; True if ROS failed.

    ``priority``: the receiving threads' ``SCHED_FIFO`` priority (0: normal scheduling).
    """
    from sclerp_mpc_ros.nodes.garbage import freeze_start_up_objects
    from sclerp_mpc_ros.tools.ros_node import tool_node
    from sclerp_mpc_ros.tools.subscription_taker import SubscriptionTaker
    try:
        with tool_node('sclerp_recorder', args.namespace, services=False) as node:
            now = node.get_clock().now
            # raw subscriptions whose messages the taker takes (the callback is never called);
            # no message-lost event callback: it deadlocks (stream_gaps)
            subscriptions = [node.create_subscription(
                message_class(msgtype), topic, _not_called, subscriber_qos(qos), raw=True)
                for topic, msgtype, qos in selected]
            put = thread.inbox.put

            def deliver(index: int, stamp: int, data: bytes) -> None:
                put((index, stamp, data))

            with SubscriptionTaker(node.context, subscriptions,
                                   lambda: now().nanoseconds) as taker:
                raise_reception_threads(priority)
                freeze_start_up_objects()
                print(f'recording {len(selected)} topics to {args.dir} '
                      f'({args.storage}, flush every {args.flush_period:g} s); Ctrl-C stops',
                      flush=True)
                deadline = (time.monotonic() + args.duration) if args.duration else None
                while stop.signal is None and thread.is_alive():
                    if deadline is not None and time.monotonic() >= deadline:
                        break
                    taker.take(SPIN_TIMEOUT, deliver)
                if stop.signal is not None:
                    _drain(taker, deliver, thread)
            return thread.error is not None or not thread.is_alive()
    except Exception as error:  # noqa: BLE001 - reported, the bag is still closed
        print(f'error: {error!r}', file=sys.stderr)
        return True


def _not_called(_message) -> None:
    """Do nothing: the SubscriptionTaker takes the raw subscriptions' messages."""


def _drain(taker, deliver, thread: BagWriterThread) -> None:
    """
    Take what DDS has delivered but the recorder has not taken yet.

    A recorder that lags its publishers (a loaded machine) would otherwise lose the end of
    the run, or a large latched message still queued, at SIGINT. Takes until no message came
    for :data:`DRAIN_QUIET` s, at most :data:`DRAIN_TIMEOUT` s.
    """
    deadline = time.monotonic() + DRAIN_TIMEOUT
    last_change = time.monotonic()
    while thread.is_alive() and time.monotonic() < deadline:
        taken = taker.take(0.02, deliver)
        now = time.monotonic()
        if taken:
            last_change = now
        elif now - last_change >= DRAIN_QUIET:
            return


def register(subparsers) -> None:
    """Add ``record`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser(
        'record', help='record the cascade topics to a rosbag2 folder',
        description=__doc__.split('\n\n')[1])
    parser.add_argument('dir', help='bag folder to create (must not exist)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='topics to record (default: all of the cascade)')
    parser.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3',
                        help='storage plugin (default sqlite3: survives SIGKILL)')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML the nodes run with, stored in the bag for plot '
                             'and report (repeatable, merged over the installed config)')
    parser.add_argument('--flush-period', type=positive_float, default=0.5, metavar='S',
                        help='commit to disk every S seconds (default 0.5)')
    parser.add_argument('--duration', type=positive_float, metavar='S',
                        help='stop after S seconds (default: until Ctrl-C / SIGTERM)')
    parser.add_argument('--priority', type=fifo_priority, default=PRIORITY, metavar='P',
                        help=f'SCHED_FIFO priority of the receiving threads, 0: normal '
                             f'scheduling (default {PRIORITY}: below the 1 kHz pair and the '
                             f'MPC, above every normal process; the DDS reception threads '
                             f'at {RECEPTION_PRIORITY} or P if higher; without the '
                             f'permission: a warning, normal scheduling)')
    add_namespace_argument(parser, 'record the cascade')
    parser.set_defaults(run=command_record)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.record DIR ...`` (the same as ``sclerp-mpc record``)."""
    return tool_main(register, 'record', argv)


if __name__ == '__main__':
    sys.exit(main())
