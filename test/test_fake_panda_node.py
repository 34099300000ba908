"""
The fake_panda node's tick loop on a clock of the test's own (no executor spins it).

A late timer callback steps the ticks it skipped as the arm would have stepped them on time:
bridged or held while the last command is fresh, then ramped to rest once it is stale
(``COMMAND_TIMEOUT_PERIODS``). The oracle is the same node ticked on time.
"""
import numpy as np
import pytest
import rclpy
from rclpy.time import Time
from sclerp_mpc_ros.nodes.fake_panda import COMMAND_TIMEOUT_PERIODS, FakePandaNode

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
            node._keep(np.full(7, 2.0e-3 * k), node._state_stamp)   # 2 rad/s^2 ramp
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
