"""Timed requests: keypoints with their durations, as a MultiDOFJointTrajectory."""
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError, KeypointList
from sclerp_mpc_ros.nodes.keypoint_planner import timed_targets
from sclerp_mpc_ros.tools.send_keypoints import main, timed_message

POSES = [dq.from_position_quaternion_xyzw(p, [1.0, 0.0, 0.0, 0.0])
         for p in ([0.4, 0.0, 0.4], [0.45, 0.1, 0.4], [0.45, 0.1, 0.3])]


def test_durations_travel_as_times_from_start_and_come_back():
    keypoints = KeypointList('panda_link0', tuple(
        Keypoint(pose, duration) for pose, duration in zip(POSES, (0.5, 1.25, 2.0))))
    message = timed_message(keypoints)
    times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in message.points]
    assert times == pytest.approx([0.5, 1.75, 3.75], abs=1e-9)
    targets = timed_targets(message)
    assert [d for *_, d in targets] == pytest.approx([0.5, 1.25, 2.0], abs=1e-9)
    for (position, quaternion, _), pose in zip(targets, POSES):
        back = dq.from_position_quaternion_xyzw(position, quaternion)
        assert dq.rotation_angle(dq.mul(dq.conj(pose), back)) < 1e-9


def test_a_timed_request_with_times_that_do_not_increase_is_refused():
    keypoints = KeypointList('panda_link0', tuple(Keypoint(p, 1.0) for p in POSES))
    message = timed_message(keypoints)
    message.points[2].time_from_start = message.points[1].time_from_start
    with pytest.raises(KeypointError, match='keypoint 2: time_from_start 2.000000 s does not'):
        timed_targets(message)
    message.points[0].time_from_start.sec, message.points[0].time_from_start.nanosec = 0, 0
    with pytest.raises(KeypointError, match='keypoint 0'):
        timed_targets(message)
    message = timed_message(keypoints)
    message.points[1].transforms.append(message.points[1].transforms[0])
    with pytest.raises(KeypointError, match='keypoint 1: 2 transforms'):
        timed_targets(message)
    message.points = []
    with pytest.raises(KeypointError, match='without points'):
        timed_targets(message)


@pytest.mark.parametrize('mode, message', [
    ('--timed', 'keypoints [1] have none'),
    ('--action', 'every keypoint or of none; keypoints [1] have none')])
def test_send_keypoints_timed_or_action_needs_every_duration_or_none(
        tmp_path, capsys, mode, message):
    path = tmp_path / 'keypoints.yaml'
    path.write_text('frame_id: panda_link0\nkeypoints:\n'
                    '  - {position: [0.40, 0.0, 0.40], orientation: [1, 0, 0, 0], duration: 1}\n'
                    '  - {position: [0.45, 0.1, 0.40], orientation: [1, 0, 0, 0]}\n')
    assert main([str(path), mode]) == 2
    assert message in capsys.readouterr().err
    assert main([str(path), '--action', '--timed']) == 2   # one way or the other


def test_an_action_goal_carries_the_times_from_start():
    from sclerp_mpc_ros.tools.send_action import goal_message
    from sclerp_mpc_ros.tools.send_keypoints import keypoint_message
    keypoints = KeypointList('panda_link0', tuple(
        Keypoint(pose, duration) for pose, duration in zip(POSES, (0.5, 1.25, 2.0))))
    goal = goal_message(keypoint_message(keypoints), [0.5, 1.25, 2.0])
    assert list(goal.time_from_start) == pytest.approx([0.5, 1.75, 3.75], abs=1e-12)
    assert len(goal.keypoints.poses) == 3 and goal.keypoints.header.frame_id == 'panda_link0'
    assert list(goal_message(keypoint_message(keypoints), [None] * 3).time_from_start) == []
