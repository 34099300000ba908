"""
Status changes and their time: ``changed_ns`` in every status, the latencies read from a bag.

``bag.status_change_latencies`` on hand-made bags (one topic shared by two nodes, as
/sclerp/mpc_status is by the MPC and the controller); ``CascadeNode.report_status`` on a
node that no executor spins (publishing needs none). The latencies of real runs are a
benchmark (docs/benchmarks.md).
"""
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
import rclpy
from rclpy.time import Time
from sclerp_mpc_ros.nodes.diagnostics import CHANGED_KEY, OK, status_array
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.tools import bag

MS = 1_000_000


def _topic(name, rows):
    """
    Build a DiagnosticArray topic from ``(receive_ns, status name, changed_ns)`` rows.

    Rows of four carry a header stamp of their own; else the message was sent 1 ms before it
    was received.
    """
    rows = [row if len(row) == 4 else (*row, row[0] - MS) for row in rows]
    return bag.Topic(name=name, msgtype='diagnostic_msgs/msg/DiagnosticArray',
                     receive_ns=np.array([row[0] for row in rows], dtype=np.int64),
                     stamp_ns=np.array([row[3] for row in rows], dtype=np.int64),
                     diagnostics=[{node: {bag.STATUS_CHANGED_KEY: str(changed), 'x': '1'}}
                                  for _, node, changed, _ in rows])


def _bag(*topics):
    return bag.Bag(path=Path('.'), metadata={}, start_ns=0, topics={t.name: t for t in topics})


def test_the_bag_reader_names_the_key_the_nodes_write():
    assert bag.STATUS_CHANGED_KEY == CHANGED_KEY


def test_latency_is_counted_once_per_change_and_per_node():
    status = _topic('/sclerp/mpc_status', [
        (100 * MS, 'mpc', 40 * MS),                      # first seen: not a change the bag saw
        (101 * MS, 'kinematic_controller', 90 * MS),     # first of another node
        (109 * MS, 'mpc', 40 * MS),                      # same status code as before
        (118 * MS, 'mpc', 112 * MS),                     # a change 6 ms on the way
        (130 * MS, 'kinematic_controller', 105 * MS),    # held back and sent late: 25 ms
        (131 * MS, 'kinematic_controller', 105 * MS)])
    planner = _topic('/sclerp/planner_status', [(50 * MS, 'keypoint_planner', 49 * MS),
                                                (300 * MS, 'keypoint_planner', 299 * MS)])
    aggregate = _topic(bag.AGGREGATE_DIAGNOSTICS, [(10 * MS, 'mpc', 1 * MS),
                                                   (900 * MS, 'mpc', 2 * MS)])
    changes = bag.status_change_latencies(_bag(status, planner, aggregate))
    latencies = changes.latency
    assert changes.replayed == {}
    assert set(latencies) == {'mpc', 'kinematic_controller', 'keypoint_planner'}
    np.testing.assert_allclose(latencies['mpc'], [0.006])
    np.testing.assert_allclose(latencies['kinematic_controller'], [0.025])
    np.testing.assert_allclose(latencies['keypoint_planner'], [0.001])
    assert {name: list(moments) for name, moments in changes.changed_ns.items()} == {
        'mpc': [112 * MS], 'kinematic_controller': [105 * MS], 'keypoint_planner': [299 * MS]}


def test_statuses_without_the_key_give_no_latency():
    old = bag.Topic(name='/fake_panda/status', msgtype='diagnostic_msgs/msg/DiagnosticArray',
                    receive_ns=np.array([1, 2], dtype=np.int64),
                    diagnostics=[{'fake_panda': {}}, {'fake_panda': {}}])
    old.stamp_ns = np.array([0, 1], dtype=np.int64)
    assert bag.status_change_latencies(_bag(old)) == bag.StatusChanges(
        latency={}, replayed={}, changed_ns={})


def test_a_status_topic_with_no_message_gives_no_latency():
    silent = bag.Topic(name='/sclerp/planner_status',
                       msgtype='diagnostic_msgs/msg/DiagnosticArray',
                       receive_ns=np.zeros(0, dtype=np.int64))   # no stamps: none decoded
    assert bag.status_change_latencies(_bag(silent)) == bag.StatusChanges(
        latency={}, replayed={}, changed_ns={})


def test_a_history_replayed_at_a_late_match_is_not_a_late_change():
    """WAITING and READY sent before the subscriber matched, received together at the match."""
    planner = _topic('/sclerp/planner_status', [
        (1500 * MS, 'keypoint_planner', 10 * MS, 10 * MS),      # WAITING, latched
        (1500 * MS, 'keypoint_planner', 400 * MS, 400 * MS),    # READY, latched: replayed
        (3000 * MS, 'keypoint_planner', 2990 * MS, 2991 * MS),  # PLANNED: 10 ms
        # the subscriber stalled 200 ms: the repeat of PLANNED and the next change came together
        (3300 * MS, 'keypoint_planner', 2990 * MS, 3099 * MS),
        (3300 * MS, 'keypoint_planner', 3100 * MS, 3100 * MS)])
    changes = bag.status_change_latencies(_bag(planner))
    assert changes.replayed == {'keypoint_planner': 1}
    np.testing.assert_allclose(changes.latency['keypoint_planner'], [0.010, 0.200])
    assert list(changes.changed_ns['keypoint_planner']) == [2990 * MS, 3100 * MS]


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    made = FakePandaNode(context=context)
    yield made
    made.destroy_node()
    rclpy.shutdown(context=context)


def _changed(array: DiagnosticArray) -> int:
    return int({kv.key: kv.value for kv in array.status[0].values}[CHANGED_KEY])


def test_report_status_keeps_the_time_of_the_last_code_change(node):
    publisher = node.create_publisher(DiagnosticArray, '/test_status_latency', 10)

    def report(message, stamp_ns, changed_ns=None):
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        array = status_array('fake_panda', OK, message, {'a': 1}, stamp)
        node.report_status(publisher, array, changed_ns)
        return _changed(array)

    assert report('OK', 1000 * MS) == 1000 * MS            # a new code: its own stamp
    assert report('OK', 1100 * MS) == 1000 * MS            # the same code: the change before
    assert report('OK', 1200 * MS, 1150 * MS) == 1000 * MS  # a caller's time only on a change
    assert report('RAMPING_TO_REST', 1300 * MS, 1290 * MS) == 1290 * MS   # held back 10 ms
    assert report('OK', 1400 * MS) == 1400 * MS
    assert node.diagnostic.message == 'OK'


def test_the_first_status_of_a_code_is_found_by_node_and_code():
    def topic(name, rows):
        return bag.Topic(name=name, msgtype='diagnostic_msgs/msg/DiagnosticArray',
                         receive_ns=np.array([r for r, _, _ in rows], dtype=np.int64),
                         stamp_ns=np.array([r - MS for r, _, _ in rows], dtype=np.int64),
                         diagnostics=[{node: {'status': code}} for _, node, code in rows])
    status = topic('/sclerp/mpc_status', [(10 * MS, 'kinematic_controller', 'OK'),
                                          (20 * MS, 'mpc', 'STOPPING'),
                                          (30 * MS, 'kinematic_controller', 'STOPPING'),
                                          (40 * MS, 'kinematic_controller', 'STOPPING')])
    repeated = topic(bag.AGGREGATE_DIAGNOSTICS, [(5 * MS, 'kinematic_controller', 'STOPPING')])
    data = _bag(status, repeated)
    assert bag.first_status_ns(data, 'kinematic_controller', 'STOPPING') == 30 * MS
    assert bag.first_status_ns(data, 'mpc', 'STOPPING') == 20 * MS
    assert bag.first_status_ns(data, 'kinematic_controller', 'ERROR') is None
