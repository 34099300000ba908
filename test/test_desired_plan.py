"""The MPC's plan of the next steps: its jerks, its states, its step lookup and its message."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.desired_motion import MotionSegment, plan_segments, plan_step
from sclerp_mpc_ros.core.mpc import MpcStatus, segment_at, TwistMpc
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.tracker import MpcTracker
from sclerp_mpc_ros.nodes.conversions import plan_to_trajectory, trajectory_to_plan
from trajectory_msgs.msg import MultiDOFJointTrajectory

START = dq.from_position_quaternion_xyzw([0.4, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0])


def tracker_on_a_line():
    """Return a tracker at rest on START with a 0.3 m line (and a turn) as its path."""
    config = params.mpc_config(params.load_parameters()['mpc'])
    turned = np.array([1.0, 0.3, 0.0, 0.0]) / np.linalg.norm([1.0, 0.3, 0.0, 0.0])
    goal = dq.from_position_quaternion_xyzw([0.5, -0.2, 0.55], turned)
    poses = sm.sclerp(START, goal, np.linspace(0.0, 1.0, 60))
    tracker = MpcTracker(TwistMpc(config))
    tracker.seed(START)
    tracker.set_path(path_from_poses(poses, config.period))
    return tracker, config


def test_the_planned_jerks_start_with_the_applied_one_and_keep_every_limit():
    tracker, config = tracker_on_a_line()
    worst = np.zeros(3)
    for i in range(40):
        state = tracker.mpc.state
        segment, result = tracker.step(i * config.period)
        assert result.status == MpcStatus.SOLVED
        jerks = result.planned_jerks
        assert jerks.shape == (config.control_horizon, 6)
        np.testing.assert_array_equal(jerks[0], result.jerk)
        # the plan, integrated from the step's start (the oracle: the exact zero-order hold)
        twist, acceleration = state.twist, state.acceleration
        for jerk in jerks:
            worst = np.maximum(worst, [np.max(np.abs(twist) / config.twist_limit),
                                       np.max(np.abs(acceleration) / config.acceleration_limit),
                                       np.max(np.abs(jerk) / config.jerk_limit)])
            twist, acceleration = segment_at(twist, acceleration, jerk, config.period)
    assert np.all(worst <= 1.0 + 1e-9), worst
    assert worst[0] > 0.2, 'the line did not move the plan'


def test_a_plan_is_one_continuous_motion_and_each_step_is_found_by_time():
    tracker, config = tracker_on_a_line()
    for i in range(15):
        segment, result = tracker.step(10.0 + i * config.period)
    dt = config.period
    plan = plan_segments(segment, result.planned_jerks, dt)
    assert len(plan) == config.control_horizon and plan[0] is segment
    for k, (before, after) in enumerate(zip(plan, plan[1:])):
        pose, twist, acceleration = before.sample(dt)
        assert after.start_time == pytest.approx(segment.start_time + (k + 1) * dt, abs=1e-12)
        np.testing.assert_allclose(after.pose, pose, atol=1e-15)
        np.testing.assert_allclose(after.twist, twist, atol=1e-15)
        np.testing.assert_allclose(after.acceleration, acceleration, atol=1e-12)
        np.testing.assert_array_equal(after.jerk, result.planned_jerks[k + 1])
    # the MPC's next step starts where the plan's second step does (same pose, same state)
    following, _ = tracker.step(segment.start_time + dt)
    np.testing.assert_allclose(following.pose, plan[1].pose, atol=1e-15)
    np.testing.assert_allclose(following.twist, plan[1].twist, atol=1e-15)
    start = plan[0].start_time
    assert plan_step(plan, start - 1.0) is plan[0]
    assert plan_step(plan, start + 0.5 * dt) is plan[0]
    assert plan_step(plan, start + 3.5 * dt) is plan[3]
    assert plan_step(plan, start + 100 * dt) is plan[-1]
    assert plan_step(plan[:1], start + 100 * dt) is plan[0]


def random_plan(steps, rng):
    pose = dq.from_position_quaternion_xyzw(rng.uniform(-0.5, 0.5, 3),
                                            rng.normal(size=4) / 2.0)
    pose = dq.normalize(pose)
    first = MotionSegment(1234.5678, pose, rng.normal(size=6) * 0.1, rng.normal(size=6),
                          rng.normal(size=6) * 50.0)
    jerks = np.vstack((first.jerk, rng.normal(size=(steps - 1, 6)) * 50.0))
    return plan_segments(first, jerks, 0.009)


@pytest.mark.parametrize('steps', [1, 4, 10])
def test_the_plan_survives_the_wire(steps):
    plan = random_plan(steps, np.random.default_rng(steps))
    message = plan_to_trajectory(plan, 0.009, 'panda_link0')
    assert len(message.points) == steps + 1
    back = trajectory_to_plan(deserialize_message(serialize_message(message),
                                                  MultiDOFJointTrajectory))
    assert len(back) == steps
    for sent, received in zip(plan, back):
        assert received.start_time == pytest.approx(sent.start_time, abs=1e-9)   # ns stamps
        np.testing.assert_allclose(dq.shortest(received.pose), dq.shortest(sent.pose),
                                   atol=1e-15)
        np.testing.assert_allclose(received.twist, sent.twist, atol=1e-15)
        np.testing.assert_allclose(received.acceleration, sent.acceleration, atol=1e-15)
        np.testing.assert_allclose(received.jerk, sent.jerk, rtol=1e-9, atol=1e-9)


def test_a_malformed_plan_is_refused_with_the_reason():
    message = plan_to_trajectory(random_plan(4, np.random.default_rng(0)), 0.009, 'base')
    single = plan_to_trajectory(random_plan(1, np.random.default_rng(0)), 0.009, 'base')
    del single.points[1]
    with pytest.raises(ValueError, match='at least 2 points'):
        trajectory_to_plan(single)
    uneven = deserialize_message(serialize_message(message), MultiDOFJointTrajectory)
    uneven.points[3].time_from_start.nanosec += 2000
    with pytest.raises(ValueError, match='steps must be equal'):
        trajectory_to_plan(uneven)
    scaled = deserialize_message(serialize_message(message), MultiDOFJointTrajectory)
    scaled.points[2].transforms[0].rotation.w *= 1.5
    with pytest.raises(ValueError, match='not rotations'):
        trajectory_to_plan(scaled)
    broken = deserialize_message(serialize_message(message), MultiDOFJointTrajectory)
    broken.points[4].accelerations[0].linear.y = float('nan')
    with pytest.raises(ValueError, match='non-finite'):
        trajectory_to_plan(broken)


def test_the_controller_evaluates_the_plan_at_the_joint_state_stamp():
    from sclerp_mpc_ros.nodes.kinematic_controller import control_time, STAMP_TRUST
    now = 1_700_000_000 * 10**9
    ms = 10**6
    # the arm's tick grid may run ahead of this clock (rounded ticks), a late state behind it
    for offset in (-0.6 * ms, -1, 0, 0.4 * ms, 3 * ms, STAMP_TRUST * 1e9):
        assert control_time(int(now - offset), now) == pytest.approx((now - offset) * 1e-9)
    # a stamp of another clock (far from this one): the current time
    for offset in (-2 * STAMP_TRUST * 1e9, 2 * STAMP_TRUST * 1e9, now):
        assert control_time(int(now - offset), now) == pytest.approx(now * 1e-9)
