"""
``sclerp-mpc record``: a recorder subprocess against an in-process publisher.

The publisher (its own rclpy Context) sends JointState at about 500 Hz with a sequence
number in ``position[0]`` and a latched PoseArray (and can be held silent); the recorder is
stopped by SIGINT, SIGTERM or SIGKILL and the bag is read back with rosbags.
"""
from __future__ import annotations

import os
from pathlib import Path
import queue
import re
import shutil
import signal
import subprocess
import threading
import time

from conftest import ContextNode, may_use_fifo, python_module, read_lines
from conftest import thread_scheduling, wait_for_line
import numpy as np
import pytest
from sclerp_mpc_ros import scheduling
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.mpc import MpcNode
from sclerp_mpc_ros.tools import bag, bag_metadata, record, stream_gaps
import yaml

RATE_HZ = 500.0
RECORD_S = 1.5


class Publisher(ContextNode):
    """JointState at RATE_HZ from a thread and one latched path, in a private Context."""

    def __init__(self) -> None:
        from geometry_msgs.msg import Pose, PoseArray
        from sensor_msgs.msg import JointState
        super().__init__('test_record_publisher')
        self.joint_states = self.node.create_publisher(JointState, topics.JOINT_STATES,
                                                       topics.CONTROL_QOS)
        self.path = self.node.create_publisher(PoseArray, topics.PATH, topics.LATCHED_QOS)
        path = PoseArray()
        path.header.frame_id = 'panda_link0'
        path.poses = [Pose() for _ in range(3)]
        path.poses[2].position.x = 0.5
        self.path.publish(path)
        self._message = JointState()
        self._message.name = ['joint']
        self.sent: list[tuple[int, int]] = []  # (sequence number, wall time ns)
        self.silent_until = 0.0   # monotonic time [s] until which nothing is sent
        self.start(self._run)

    def _run(self) -> None:
        period, began, sequence = 1.0 / RATE_HZ, time.monotonic(), 0
        while not self._stop.is_set():
            if time.monotonic() < self.silent_until:
                time.sleep(self.silent_until - time.monotonic())
                began = time.monotonic() - sequence * period   # no catching up
            now = time.time_ns()
            self._message.header.stamp.sec, self._message.header.stamp.nanosec = divmod(
                now, 10**9)
            self._message.position = [float(sequence)]
            self.joint_states.publish(self._message)
            self.sent.append((sequence, now))
            sequence += 1
            delay = began + sequence * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def sequence(self) -> int:
        return self.sent[-1][0] if self.sent else -1


@pytest.fixture
def publisher():
    source = Publisher()
    yield source
    source.close()


def _drain(lines: queue.Queue, seen: list[str]) -> None:
    while (line := lines.get(timeout=5)) is not None:
        seen.append(line)


def _start_recording(ros_popen, publisher, path, *options):
    """Start the recorder and return (process, lines, output, first sequence recorded)."""
    process = ros_popen(python_module('sclerp_mpc_ros.tools.record', path, '--topics',
                                      topics.JOINT_STATES, topics.PATH,
                                      '--flush-period', '0.25', *options),
                        stdout=subprocess.PIPE, text=True)
    lines, seen = read_lines(process), []
    wait_for_line(lines, seen, re.escape(f'first message on {topics.JOINT_STATES}'), 20.0)
    return process, lines, seen, publisher.sequence() + 1


def _sequences(path) -> np.ndarray:
    data = bag.read_bag(path)
    return data.topics[topics.JOINT_STATES].fields['position'][:, 0].astype(int)


@pytest.mark.parametrize('stop, storage', [(signal.SIGINT, 'sqlite3'),
                                           (signal.SIGTERM, 'sqlite3'),
                                           (signal.SIGINT, 'mcap')])
def test_stop_by_signal_closes_a_complete_bag(tmp_path, ros_popen, publisher, stop, storage):
    path = tmp_path / 'bag'
    process, lines, seen, first = _start_recording(ros_popen, publisher, path,
                                                   '--storage', storage)
    time.sleep(RECORD_S)
    last = publisher.sequence()
    process.send_signal(stop)
    assert process.wait(timeout=15) == 0
    wait_for_line(lines, seen, re.escape(f'stopped by {signal.Signals(stop).name}'), 5.0)

    metadata = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['version'] == 9
    assert metadata['storage_identifier'] == storage
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['topics_with_message_count']}
    assert counts[topics.PATH] == 1, 'the latched path reaches a late recorder'
    for entry in metadata['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert meta['type_description_hash'].startswith('RIHS01_')
        assert meta['offered_qos_profiles'][0]['reliability'] in ('reliable', 'best_effort')
    path_qos = next(t['topic_metadata']['offered_qos_profiles'][0]
                    for t in metadata['topics_with_message_count']
                    if t['topic_metadata']['name'] == topics.PATH)
    assert path_qos['durability'] == 'transient_local'

    sequences = _sequences(path)
    assert counts[topics.JOINT_STATES] == len(sequences)
    window = sequences[(sequences >= first) & (sequences <= last)]
    sent = last - first + 1
    assert sent > 0.5 * RATE_HZ * RECORD_S
    assert len(window) > 0.8 * sent, f'recorded {len(window)} of {sent}'
    assert np.all(np.diff(sequences) > 0), 'bag order is receive order'
    _drain(lines, seen)
    assert f'  {topics.JOINT_STATES}: {len(sequences)}' in seen, 'counts printed on exit'


def test_a_silent_stream_is_reported_as_a_hole_in_its_stamps(tmp_path, ros_popen, publisher):
    path = tmp_path / 'bag'
    process, lines, seen, _ = _start_recording(ros_popen, publisher, path)
    time.sleep(0.5)
    publisher.silent_until = time.monotonic() + 0.3
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15) == 0
    _drain(lines, seen)
    holes = [float(m.group(1)) for line in seen if (m := re.fullmatch(
        rf'hole of ([0-9.]+) ms in the header stamps of {topics.JOINT_STATES}', line))]
    # the oracle: the holes of what was sent, after the recorder had the stream's period;
    # besides the silence, the publisher (a thread of this process) may really stall
    sent = dict(publisher.sent)
    stamps = np.array([sent[sequence] for sequence in _sequences(path)], dtype=np.int64)
    steps = np.diff(stamps[stream_gaps.PERIOD_SAMPLES:]) * 1e-6
    expected = steps[steps >= 1e3 * stream_gaps.REPORTED_HOLE]
    np.testing.assert_allclose(holes, expected, atol=0.06, err_msg=str(seen))
    assert sum(1 for hole in holes if 290.0 <= hole <= 600.0) == 1, seen
    gaps = seen[seen.index('gaps (holes in the header stamps of a stream):'):]
    summary = next(line for line in gaps if line.startswith(f'  {topics.JOINT_STATES}: '))
    match = re.fullmatch(rf'  {topics.JOINT_STATES}: (\d+) stamp holes > 5 periods '
                         r'\(period ([0-9.]+) ms\), longest stamp step ([0-9.]+) ms', summary)
    assert match, summary
    assert int(match.group(1)) >= len(holes)
    assert float(match.group(3)) == pytest.approx(max(holes), abs=0.1)
    assert float(match.group(2)) == pytest.approx(1e3 / RATE_HZ, rel=0.5)
    assert f'  {topics.PATH}: not a stream' in gaps, 'an event topic has no stamp holes'


def test_sigkill_keeps_all_but_the_last_second(tmp_path, ros_popen, publisher):
    path = tmp_path / 'bag'
    process, _, _, first = _start_recording(ros_popen, publisher, path)
    time.sleep(RECORD_S + 0.5)
    killed_ns = time.time_ns()
    process.kill()
    process.wait(timeout=10)
    # Readable as it is (metadata.yaml rewritten on every flush) ...
    from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        assert reader.message_count > 0
    # ... and completely after read_bag's recovery (hot journal rolled back).
    sequences = _sequences(path)
    assert (path / 'metadata.yaml').is_file()
    expected = [seq for seq, sent_ns in publisher.sent
                if seq >= first and sent_ns <= killed_ns - 1_000_000_000]
    assert len(expected) > 0.5 * RATE_HZ * (RECORD_S - 0.5)
    recorded = set(sequences.tolist())
    kept = sum(seq in recorded for seq in expected)
    assert kept > 0.8 * len(expected), f'{kept} of {len(expected)} before kill - 1 s'
    assert bag.read_bag(path).topic(topics.PATH) is not None


class _Backlog:
    """A taker whose ``take`` hands over one queued message per call, then none."""

    def __init__(self, queued: int, live: bool = False) -> None:
        self.queued, self.live, self.delivered = queued, live, 0

    def take(self, timeout: float, deliver) -> int:
        if self.queued > 0 or self.live:
            self.queued -= 1
            deliver(0, time.time_ns(), b'')
            return 1
        time.sleep(timeout)
        return 0

    def count(self, *_item) -> None:
        self.delivered += 1


class _Alive:
    @staticmethod
    def is_alive() -> bool:
        return True


def test_a_stopped_recorder_takes_what_is_queued_then_closes():
    """
    The drain after SIGINT: it takes a backlog to the end, then stops once nothing comes.

    (A recorder held with SIGSTOP as the backlog's source passed here and failed in CI:
    DDS dropped what was sent to the stopped process, so the case did not show the drain.)
    """
    backlog = _Backlog(300)
    began = time.monotonic()
    record._drain(backlog, backlog.count, _Alive())
    quiet = time.monotonic() - began
    assert backlog.delivered == 300 and backlog.queued == 0
    assert record.DRAIN_QUIET <= quiet < record.DRAIN_TIMEOUT
    # a live stream keeps coming: the drain ends at its deadline
    live = _Backlog(0, live=True)
    began = time.monotonic()
    record._drain(live, live.count, _Alive())
    assert record.DRAIN_TIMEOUT <= time.monotonic() - began < record.DRAIN_TIMEOUT + 0.5


@pytest.mark.parametrize('options, priority', [((), record.PRIORITY),
                                               (('--priority', '3'), 3),
                                               (('--priority', '6'), 6),
                                               (('--priority', '0'), 0)])
def test_the_receiving_threads_run_at_the_priority_asked(tmp_path, ros_popen, publisher,
                                                         options, priority):
    """At P the receiving and DDS threads, at reception_priority(P) the reception ones."""
    if priority and not may_use_fifo():
        pytest.skip('no permission for SCHED_FIFO here')
    process, lines, seen, _ = _start_recording(ros_popen, publisher, tmp_path / 'bag',
                                               *options)
    threads = thread_scheduling(process.pid)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15) == 0
    reception = {tid: value[1:] for tid, value in threads.items()
                 if scheduling.RECEPTION_THREAD.fullmatch(value[0])}
    others = {tid: value[1:] for tid, value in threads.items() if tid not in reception}
    # a joining process (middleware): the nodes send to it over UDP, it has no shared-memory port
    names = [threads[tid][0] for tid in reception]
    assert any(name.startswith('dds.udp.') for name in names), threads
    assert not any(name.startswith('dds.shm.') for name in names), threads
    normal = (os.SCHED_OTHER, 0)
    if priority == 0:
        assert {value[1:] for value in threads.values()} == {normal}
        return
    fifo = (os.SCHED_FIFO, priority)
    assert others[process.pid] == fifo, 'the thread that takes the messages'
    assert sum(1 for value in others.values() if value == fifo) >= 2, 'and DDS threads'
    assert set(reception.values()) == {(os.SCHED_FIFO, record.reception_priority(priority))}
    assert set(others.values()) == {fifo, normal}, 'the bag writer thread normal'


def test_the_reception_threads_run_above_the_mpc_unless_asked_higher_or_normal():
    assert [record.reception_priority(p) for p in (0, 1, 3, 4, 6)] == [0, 4, 4, 4, 6]
    assert record.RECEPTION_PRIORITY > MpcNode.REALTIME_PRIORITY > record.PRIORITY
    reception = [name for name in ('dds.shm.25415', 'dds.udp.7400', 'dds.tcp.5100',
                                   'dds.shm.wdog', 'dds.ev.0', 'dds.asyn.0.0', 'python3')
                 if scheduling.RECEPTION_THREAD.fullmatch(name)]
    assert reception == ['dds.shm.25415', 'dds.udp.7400', 'dds.tcp.5100']


def test_threads_are_raised_by_name_and_the_others_keep_their_policy():
    if not may_use_fifo():
        pytest.skip('no permission for SCHED_FIFO here')
    named, done, seen = threading.Event(), threading.Event(), {}

    def worker():
        seen['tid'] = threading.get_native_id()
        Path(f'/proc/self/task/{seen["tid"]}/comm').write_text('sclerp.test.1')
        named.set()
        done.wait(10.0)
        seen['policy'] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    thread = threading.Thread(target=worker)
    thread.start()
    try:
        assert named.wait(10.0)
        assert scheduling.raise_threads(lambda name: name == 'sclerp.test.1', 2) == [
            'sclerp.test.1']
    finally:
        done.set()
        thread.join()
    assert seen['policy'] == (os.SCHED_FIFO, 2)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_without_the_permission_it_records_at_the_normal_priority(tmp_path, ros_popen,
                                                                  publisher):
    """A recorder with CAP_SYS_NICE dropped (setpriv) warns, runs normally, closes its bag."""
    if shutil.which('setpriv') is None:
        pytest.skip('no setpriv (util-linux) here')
    path = tmp_path / 'bag'
    process = ros_popen(['setpriv', '--bounding-set=-sys_nice', '--inh-caps=-sys_nice',
                         *python_module('sclerp_mpc_ros.tools.record', path, '--topics',
                                        topics.JOINT_STATES, '--duration', '8')],
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert 'recording at the normal priority' in err
    assert f'first message on {topics.JOINT_STATES}' in out, 'matched within the 8 s'
    assert len(_sequences(path)) > RATE_HZ, out


def test_a_refused_priority_is_said_and_changes_nothing(monkeypatch):
    def refuse(*_args):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert 'Operation not permitted' in scheduling.raise_priority(realtime=1)
    assert scheduling.raise_priority() is None
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_bad_arguments_exit_2(tmp_path, capsys):
    existing = tmp_path / 'exists'
    existing.mkdir()
    assert record.main([str(existing)]) == 2
    assert 'exists' in capsys.readouterr().err
    assert record.main([str(tmp_path / 'new'), '--topics', '/not/a/topic']) == 2
    assert 'unknown topics' in capsys.readouterr().err
    for bad in ('100', '-1', 'high'):
        assert record.main([str(tmp_path / 'new'), '--priority', bad]) == 2
        assert 'from 0 to 99' in capsys.readouterr().err
    assert not (tmp_path / 'new').exists()


def test_subscriber_qos_matches_the_publishers():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    control = record.subscriber_qos(topics.CONTROL_QOS)
    assert control.reliability == ReliabilityPolicy.BEST_EFFORT
    assert control.depth >= 1000
    latched = record.subscriber_qos(topics.LATCHED_QOS)
    assert latched.reliability == ReliabilityPolicy.RELIABLE
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    # the bag holds what the publishers offer: reliable control streams
    assert topics.offered_qos(topics.CONTROL_QOS).reliability == ReliabilityPolicy.RELIABLE
    assert topics.offered_qos(topics.LATCHED_QOS) == topics.LATCHED_QOS
    qos = bag_metadata.rosbags_qos(topics.LATCHED_QOS)
    assert (qos.reliability.name, qos.durability.name, qos.depth) == (
        'RELIABLE', 'TRANSIENT_LOCAL', 1)
