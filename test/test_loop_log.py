"""LoopLog: the rcutils message path at most once a period per key (oracle: /rosout)."""
import time

from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sclerp_mpc_ros.nodes.loop_log import LoopLog


def test_loop_log_sends_once_a_period_per_key_at_the_logger_s_level():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('loop_log_test', context=context)
        listener = rclpy.create_node('loop_log_listener', context=context)
        received = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        listener.create_subscription(Log, '/rosout', received.append, qos)
        log = LoopLog(node.get_logger())
        sent = [log.warning('far', 'first'),
                log.warning('far', 'held back'),
                log.log(LoggingSeverity.WARN, 'other', 'another key'),
                log.info('fast', 'unthrottled', period=0.0),
                log.info('fast', 'again', period=0.0)]
        node.get_logger().set_level(LoggingSeverity.ERROR)
        sent += [log.warning('quiet', 'below the level'),
                 log.error('loud', 'an error')]
        time.sleep(1.05)
        sent.append(log.error('far', 'a period later'))
        assert sent == [True, False, True, True, True, False, True, True]
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        deadline = time.monotonic() + 10.0
        mine = []
        while time.monotonic() < deadline and len(mine) < 6:
            executor.spin_once(timeout_sec=0.1)
            mine = [m for m in received if m.name == 'loop_log_test']
        assert [m.msg for m in mine] == ['first', 'another key', 'unthrottled', 'again',
                                         'an error', 'a period later']
        assert [m.level for m in mine] == [Log.WARN, Log.WARN, Log.INFO, Log.INFO, Log.ERROR,
                                           Log.ERROR]
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.shutdown(context=context)
