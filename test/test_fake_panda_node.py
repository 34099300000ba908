"""
The fake_panda node's tick loop on a clock of the test's own (no executor spins it).

A late timer callback steps the ticks it skipped as the arm would have stepped them on time:
bridged or held while the last command is fresh, then ramped to rest once it is stale
(``COMMAND_TIMEOUT_PERIODS``). The oracle is the same node ticked on time.
"""
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.time import Time
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.fake_panda import COMMAND_TIMEOUT_PERIODS, FakePandaNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

PERIOD_NS = 1_000_000


class SetClock:
    """A clock the test sets: ``now()`` as rclpy's."""

    def __init__(self) -> None:
        self.ns = 1_000 * PERIOD_NS

    def now(self) -> Time:
        return Time(nanoseconds=self.ns)


@pytest.fixture
def arms():
    context = rclpy.Context()
    rclpy.init(context=context)
    made = []
    for namespace in ('on_time', 'late'):
        node = FakePandaNode(context=context, namespace=namespace)
        clock = SetClock()
        node.get_clock = lambda clock=clock: clock
        node.now_ns = lambda clock=clock: clock.ns
        made.append((node, clock))
    yield made
    for node, _ in made:
        node.destroy_node()
    rclpy.shutdown(context=context)


def tick(node, clock, ticks=1):
    """Advance the clock by ``ticks`` periods and run one timer callback."""
    clock.ns += ticks * PERIOD_NS
    node._on_timer()


@pytest.mark.parametrize('stall', [COMMAND_TIMEOUT_PERIODS // 2, 3 * COMMAND_TIMEOUT_PERIODS])
def test_ticks_a_late_timer_skipped_are_stepped_as_on_time_ticks(arms, stall):
    (on_time, on_time_clock), (late, late_clock) = arms
    for node, clock in arms:
        node._on_timer()                              # the grid starts (its first tick leads
        clock.ns += PERIOD_NS                         # by a period): from here on, on time
        for k in range(1, 31):                        # a command answering every state ...
            node._keep(np.full(7, 2.0e-3 * k), node._state_stamp, clock.ns)   # 2 rad/s^2 ramp
            tick(node, clock)
    for _ in range(stall):                            # ... then none: the one ticked on time
        tick(on_time, on_time_clock)
    tick(late, late_clock, stall)                     # and the one whose timer was late
    assert late.late_ticks == stall - 1 and on_time.late_ticks == 0
    np.testing.assert_allclose(late.arm.q, on_time.arm.q, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(late.arm.dq, on_time.arm.dq, rtol=0.0, atol=1e-12)
    moved = on_time.arm.dq
    if stall > COMMAND_TIMEOUT_PERIODS:               # stale: ramped toward rest
        assert np.all(np.abs(moved) < 0.06 - 1e-3)
    else:                                             # fresh: bridged, then held
        assert np.all(np.abs(moved) >= 0.06)


def test_a_command_kept_before_a_skipped_tick_is_applied_at_that_tick(arms):
    """
    Joint 1's commands at a = 4, 8, 12, then 8 rad/s^2 (jerk +-4000 < 7500 rad/s^3).

    The last one is kept before its tick is due; the late arm's timer then skips that tick.
    Applied there, as the on-time arm applies it, and bridged after: no violation. (Taken
    at the next tick instead, advanced a period, it read a = 4 after 12: a jerk of -8000.)
    """
    (on_time, on_time_clock), (late, late_clock) = arms
    velocities = np.cumsum([4.0, 8.0, 12.0, 8.0]) * 1e-3
    for node, clock in arms:
        node._on_timer()
        clock.ns += PERIOD_NS
        for velocity in velocities[:-1]:
            node._keep(np.array([velocity, 0, 0, 0, 0, 0, 0]), node._state_stamp, clock.ns)
            tick(node, clock)
        node._keep(np.array([velocities[-1], 0, 0, 0, 0, 0, 0]), node._state_stamp,
                   clock.ns)
    tick(on_time, on_time_clock)                   # takes it
    tick(on_time, on_time_clock)                   # none: bridged at a = 8
    tick(late, late_clock, 2)                      # skips the tick it was due at
    assert late.late_ticks == 1 and on_time.late_ticks == 0
    assert late.arm.total_violations == on_time.arm.total_violations == 0
    np.testing.assert_allclose(late.arm.q, on_time.arm.q, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(late.arm.dq, on_time.arm.dq, rtol=0.0, atol=1e-12)
    assert late.arm.dq[0] == pytest.approx(velocities[-1] + 8.0e-3)


@pytest.mark.parametrize('command_type', ['joint_state', 'float64_multi_array'])
def test_commands_are_taken_at_the_tick_with_the_time_they_were_sent(command_type):
    """Over DDS (one process): the newest command, its stamp, the publisher's send time."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        topic = '/command_taken_test'
        arm = FakePandaNode(context=context, parameter_overrides=[
            Parameter('command_type', value=command_type),
            Parameter('command_topic', value=topic)])
        sender = rclpy.create_node('command_sender', context=context)
        stamped = command_type == 'joint_state'
        publisher = sender.create_publisher(JointState if stamped else Float64MultiArray,
                                            topic, topics.CONTROL_QOS)
        velocities = np.linspace(-0.3, 0.3, 7)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        stamp = 123_456_789
        if stamped:
            message = JointState(name=list(PANDA_JOINT_NAMES), velocity=velocities.tolist())
            message.header.stamp.nanosec = stamp
        else:
            message = Float64MultiArray(data=velocities.tolist())
        before = time.time_ns()
        publisher.publish(message)
        after = time.time_ns()
        while arm._pending is None and time.monotonic() < deadline:
            arm._take_commands()
            time.sleep(0.001)
        command, taken_stamp = arm._pending
        np.testing.assert_array_equal(command, velocities)
        assert taken_stamp == (stamp if stamped else arm._state_stamp)
        assert before <= arm._last_command_time * 1e9 <= after + 1e3   # float seconds
        arm.destroy_node()
        sender.destroy_node()
    finally:
        rclpy.shutdown(context=context)
