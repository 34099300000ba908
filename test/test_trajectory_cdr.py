"""The MPC's plan as CDR bytes, against rclpy.serialization and the message conversions."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sclerp_mpc_ros.nodes.conversions import plan_to_trajectory, trajectory_to_plan
from sclerp_mpc_ros.nodes.joint_state_cdr import CdrError
from sclerp_mpc_ros.nodes.trajectory_cdr import decode_plan, encode_plan
from test_desired_plan import random_plan
from trajectory_msgs.msg import MultiDOFJointTrajectory

pytestmark = pytest.mark.ros
PERIOD = 0.009


def assert_same_plan(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.start_time == y.start_time
        for field in ('pose', 'twist', 'acceleration', 'jerk'):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field))


@pytest.mark.parametrize('steps, frame', [(1, 'base'), (4, 'panda_link0'), (10, 'a_frame_')])
def test_the_bytes_are_the_message_rclpy_serializes(steps, frame):
    plan = random_plan(steps, np.random.default_rng(steps))
    plan = [type(s)(1797000000.123456789 + s.start_time, s.pose, s.twist, s.acceleration,
                    s.jerk) for s in plan]
    message = plan_to_trajectory(plan, PERIOD, frame)
    data = encode_plan(plan, PERIOD, frame)
    # the same layout (Fast CDR leaves its padding bytes unset, so only the length compares)
    assert len(data) == len(serialize_message(message))
    assert deserialize_message(data, MultiDOFJointTrajectory) == message


@pytest.mark.parametrize('steps', [1, 4, 10])
def test_decoding_gives_the_plan_of_the_message(steps):
    plan = random_plan(steps, np.random.default_rng(10 + steps))
    message = plan_to_trajectory(plan, PERIOD, 'panda_link0')
    assert_same_plan(decode_plan(serialize_message(message)), trajectory_to_plan(message))


def test_bad_bytes_are_refused_with_the_reason():
    message = plan_to_trajectory(random_plan(4, np.random.default_rng(0)), PERIOD, 'base')
    data = serialize_message(message)
    with pytest.raises(CdrError, match='not little-endian CDR'):
        decode_plan(b'\x00\x00' + data[2:])
    for cut in (10, len(data) // 2, len(data) - 9):
        with pytest.raises(CdrError, match='truncated'):
            decode_plan(data[:cut])
    cases = []
    single = deserialize_message(data, MultiDOFJointTrajectory)
    del single.points[1:]
    cases.append((single, 'at least 2 points'))
    doubled = deserialize_message(data, MultiDOFJointTrajectory)
    doubled.points[2].velocities.append(doubled.points[2].velocities[0])
    cases.append((doubled, 'one transform, velocity and acceleration'))
    uneven = deserialize_message(data, MultiDOFJointTrajectory)
    uneven.points[3].time_from_start.nanosec += 2000
    cases.append((uneven, 'steps must be equal'))
    broken = deserialize_message(data, MultiDOFJointTrajectory)
    broken.points[4].accelerations[0].linear.y = float('nan')
    cases.append((broken, 'non-finite'))
    for bad, reason in cases:
        with pytest.raises(ValueError, match=reason):
            trajectory_to_plan(bad)          # the message path refuses it too
        with pytest.raises(ValueError, match=reason):
            decode_plan(serialize_message(bad))
