"""The planner's RViz messages: the path as nav_msgs/Path, the keypoints as markers."""
from geometry_msgs.msg import Pose
import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq
from sclerp_mpc_ros.nodes.visualization import keypoint_markers, path_message
from visualization_msgs.msg import Marker

STAMP = 1_797_000_000_123_456_789


def test_path_message_stamps_each_pose_at_its_planned_time():
    start = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    goal = dq.from_position_quaternion_xyzw([0.4, 0.1, 0.4], [0.0, 1.0, 0.0, 0.0])
    poses = sm.sclerp(start, goal, np.linspace(0.0, 1.0, 5))
    times = np.arange(5) * 0.009
    message = path_message(poses, times, 'panda_link0', STAMP)
    assert message.header.frame_id == 'panda_link0' and len(message.poses) == 5
    for sample, x, t in zip(message.poses, poses, times):
        stamp = sample.header.stamp.sec * 10**9 + sample.header.stamp.nanosec
        assert stamp == STAMP + round(t * 1e9)
        back = pose_to_dq(sample.pose)
        assert min(np.abs(back - x).max(), np.abs(back + x).max()) < 1e-12


def test_keypoint_markers_clear_then_mark_each_keypoint():
    keypoints = [fill_pose(Pose(), dq.from_position_quaternion_xyzw(p, [0.0, 0.0, 0.0, 1.0]))
                 for p in ([0.3, 0.0, 0.5], [0.4, 0.1, 0.4])]
    markers = keypoint_markers(keypoints, 'panda_link0', STAMP).markers
    assert markers[0].action == Marker.DELETEALL
    spheres = [m for m in markers[1:] if m.type == Marker.SPHERE]
    texts = [m for m in markers[1:] if m.type == Marker.TEXT_VIEW_FACING]
    assert [m.pose.position.x for m in spheres] == [0.3, 0.4]
    assert [m.text for m in texts] == ['0', '1']
    assert len({(m.ns, m.id) for m in markers[1:]}) == 4          # ids unique
    assert all(m.header.frame_id == 'panda_link0' for m in markers)
