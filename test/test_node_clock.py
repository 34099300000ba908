"""CascadeNode.now_ns: the node clock's time, read from the system clock without sim time."""
import rclpy
from rclpy.parameter import Parameter
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode


def sim_time(value: bool) -> Parameter:
    return Parameter('use_sim_time', Parameter.Type.BOOL, value)


def test_now_ns_is_the_node_clock_with_and_without_sim_time():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = FakePandaNode(context=context)
        clock = node.get_clock()
        before = clock.now().nanoseconds
        now = node.now_ns()
        assert before <= now <= clock.now().nanoseconds
        assert node.set_parameters([sim_time(True)])[0].successful
        assert clock.ros_time_is_active
        assert node.now_ns() == clock.now().nanoseconds == 0   # no /clock message yet
        assert node.set_parameters([sim_time(False)])[0].successful
        assert node.now_ns() >= now
        node.destroy_node()
        started = FakePandaNode(context=context, namespace='sim',
                                parameter_overrides=[sim_time(True)])
        assert started.now_ns() == started.get_clock().now().nanoseconds == 0
        started.destroy_node()
    finally:
        rclpy.shutdown(context=context)
