"""
The recorder's receive loop (tools/subscription_taker.py) against an in-process publisher.

The oracle for the receive times is the publisher's own clock: messages sent 10 ms apart
while nobody takes them must come out of one later take with reception times 10 ms apart,
each after its send time, not with the time of the take.
"""
from __future__ import annotations

import time

from conftest import ContextNode
import numpy as np
import pytest
from sclerp_mpc_ros.tools.subscription_taker import receive_time_ns, SubscriptionTaker

SENT = 8
SPACING_S = 0.010

pytestmark = pytest.mark.ros


def test_a_missing_reception_time_falls_back_to_the_clock():
    assert receive_time_ns({'received_timestamp': 1234}, lambda: 99) == 1234
    assert receive_time_ns({'received_timestamp': 0}, lambda: 99) == 99


def test_messages_taken_late_keep_the_times_they_were_received():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Header
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE)
    sender, receiver = ContextNode('test_taker_sender'), ContextNode('test_taker_receiver')
    try:
        publisher = sender.node.create_publisher(Header, '/test_taker', qos)
        subscriptions = [receiver.node.create_subscription(Header, '/test_taker',
                                                           lambda _m: None, qos, raw=True),
                         receiver.node.create_subscription(Header, '/test_taker_silent',
                                                           lambda _m: None, qos, raw=True)]
        deadline = time.monotonic() + 10.0
        while (publisher.get_subscription_count() < 1
               or subscriptions[0].get_publisher_count() < 1) and time.monotonic() < deadline:
            time.sleep(0.05)
        # both ends matched: sent before, a reliable sample reaches the reader only when
        # the writer repeats it, with later ones, at once
        assert publisher.get_subscription_count() == 1, 'no match in 10 s'
        assert subscriptions[0].get_publisher_count() == 1, 'no match in 10 s'
        taken: list[tuple[int, int, bytes]] = []
        with SubscriptionTaker(receiver.context, subscriptions, time.time_ns) as taker:
            sent = []
            for _ in range(SENT):
                sent.append(time.time_ns())
                publisher.publish(Header(frame_id=str(len(sent))))
                time.sleep(SPACING_S)
            time.sleep(0.1)   # nobody takes meanwhile
            took_at = time.time_ns()
            assert taker.take(1.0, lambda *item: taken.append(item)) == SENT
            assert taker.take(0.05, lambda *item: taken.append(item)) == 0, 'all in one take'
        assert [index for index, _, _ in taken] == [0] * SENT
        received = np.array([stamp for _, stamp, _ in taken])
        assert np.all(received >= np.array(sent)), 'received after it was sent'
        assert np.all(received < took_at - 50e6), 'the reception, not the take'
        spacing = np.diff(received) * 1e-9
        assert np.all(spacing > 0.5 * SPACING_S), spacing
        assert [deserialize_message(data, Header).frame_id for _, _, data in taken] == [
            str(i + 1) for i in range(SENT)], 'serialized, in the order sent'
    finally:
        receiver.close()
        sender.close()


def test_a_node_that_runs_no_executor_offers_no_service():
    from sclerp_mpc_ros.tools.ros_node import tool_node
    with tool_node('test_taker_silent_node', services=False) as node:
        assert node.get_service_names_and_types_by_node(node.get_name(), '/') == []
    with tool_node('test_taker_served_node') as node:
        served = [name for name, _ in node.get_service_names_and_types_by_node(
            node.get_name(), '/')]
        assert served == ['/test_taker_served_node/get_type_description']
